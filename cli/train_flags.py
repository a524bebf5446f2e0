"""Flags that `echo-train pretrain` and `echo-train policy` share (one definition, one help text each)."""
from __future__ import annotations

import typer

STEPS = typer.Option(20_000, "--steps", help="optimizer steps in total (a resumed run continues to this)")
LR = typer.Option(1e-4, "--lr", help="AdamW learning rate after warmup")
WARMUP_STEPS = typer.Option(500, "--warmup-steps", help="linear learning-rate warmup")
DEVICE = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N")
RESUME = typer.Option(False, "--resume", help="continue the run in --out from its last checkpoint")
WORKERS = typer.Option(2, "--workers", help="DataLoader worker processes")
THREADS = typer.Option(0, "--threads", help="torch threads on CPU (0: the cores the workers leave free)")
HOLDOUT = typer.Option(0.2, "--holdout", help="fraction of each dataset's episodes (last ids) held out")
CHECKPOINT_EVERY = typer.Option(500, "--checkpoint-every", help="steps between checkpoints")
EVAL_BATCHES = typer.Option(20, "--eval-batches", help="held-out batches in the final report")
