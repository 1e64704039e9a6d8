"""Training (torch): the thesis's stages (``loop.train_run``), checkpoints, logs, validation.

Importing this package itself is cheap; its modules import torch, which the runtime never does.
"""
