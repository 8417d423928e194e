"""Stage I: the decoder g(x, z), auto-decoder training, latent fitting, reconstruction (DESIGN §4).

Modules: ``decoder`` (Decoder), ``losses`` (data term, KL / code prior), ``data``
(samples of a workspace, batches), ``train`` (train_stage), ``checkpoint``
(checkpoints, load_trained), ``fit`` (fit_latent, fit_stage), ``reconstruct``
(extract_mesh, reconstruct_stage, interpolate_stage), ``tto`` (test-time optimisation,
DESIGN §5.5: a Stage I step with the AAAP regulariser), ``device``.
"""
