"""GenAnalysis: joint shape analysis with an AAAP-regularised implicit shape generator."""

import os

# MKL's multithreaded kernels sum in an order that changes from run to run: with two MKL threads
# two runs of the README command trained apart from step 4 on (the regulariser's value in its 8th
# digit) and ended 3 co-seg points apart. One MKL thread makes a run repeat to the bit at a fixed
# torch thread count, for ~15 % more training time. It must be set before torch loads MKL; an
# MKL_NUM_THREADS already in the environment is kept.
os.environ.setdefault("MKL_NUM_THREADS", "1")

__version__ = "0.1.0"
