"""Evaluation protocols of DESIGN §9; ``stage.evaluate_stage`` dispatches on the protocol name.

Modules: ``chamfer`` (chamfer-l2), ``coseg`` (coseg-vote, coseg-daenet),
``label_transfer`` (label-transfer-pdc), ``stage`` (the ``evaluate`` command).
"""
