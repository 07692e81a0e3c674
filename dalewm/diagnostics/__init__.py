"""Decision-metric diagnostics: does the latent cost rank plans as the real world does (no simulator, no Ray).

Entry points: ``runner.run_suite`` (any ModelAccess / RealWorld) and ``runner.run_local`` (in-process).
"""
