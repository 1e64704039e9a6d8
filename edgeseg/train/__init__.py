"""Training (torch): checkpoints, logs and curves; the training loop arrives with its issue.

Importing this package imports torch; the runtime never does.
"""
