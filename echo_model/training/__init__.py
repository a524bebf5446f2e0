"""The training engine both models use: config, device / DDP, run directory, checkpoints, metrics, the loop."""
