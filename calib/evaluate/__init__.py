"""`calib eval`: the paper's tables (methods x protocols x noise/occlusion) for our weights on any data.

Entry point for the CLI: ``calib.evaluate.harness.eval_main``.
"""
