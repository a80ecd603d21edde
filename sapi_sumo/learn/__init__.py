"""Training and evaluation: loss, metrics, checkpoints, run folders, the loop, predictions."""
