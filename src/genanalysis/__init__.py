"""GenAnalysis: joint shape analysis with an AAAP-regularised implicit shape generator."""

__version__ = "0.1.0"
