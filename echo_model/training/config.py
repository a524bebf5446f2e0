"""Optimisation and bookkeeping settings shared by both trainers. Each field's `help` is its `echo-train` flag's
help text (cli/config_flags.py generates the flags from these fields, so a default lives here and nowhere else)."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and bookkeeping of one training run (defaults: the paper's settings, Sec. V-A)."""

    steps: int = field(default=20_000, metadata={"help": "optimizer steps in total (a resumed run continues to this)"})
    batch_size: int = field(default=32, metadata={"help": "global batch, split evenly over DDP ranks"})
    lr: float = field(default=1e-4, metadata={"help": "AdamW learning rate after warmup"})
    weight_decay: float = field(default=0.05, metadata={"help": "AdamW weight decay (not on biases, norms, positions)"})
    warmup_steps: int = field(default=500, metadata={"help": "linear learning-rate warmup"})
    grad_clip: float = field(default=1.0, metadata={"help": "gradient norm clip"})
    seed: int = field(default=0, metadata={"help": "seeds the model init, the sample stream and the noise"})
    workers: int = field(default=2, metadata={"help": "DataLoader worker processes"})
    threads: int = field(default=0, metadata={"help": "torch threads on CPU (0: the cores the workers leave free)"})
    holdout: float = field(default=0.2, metadata={"help": "fraction of each dataset's episodes (last ids) held out"})
    log_every: int = field(default=1, metadata={"help": "steps between metric lines"})
    checkpoint_every: int = field(default=500, metadata={"help": "steps between checkpoints"})
    eval_batches: int = field(default=20, metadata={"help": "held-out batches in the final report"})

    def __post_init__(self):
        checks = (
            (self.steps >= 0, f"--steps must be >= 0, got {self.steps}"),
            (self.batch_size >= 2,
             f"--batch-size must be >= 2 (the variance floor is a batch statistic), got {self.batch_size}"),
            (self.lr > 0, f"--lr must be > 0, got {self.lr}"),
            (self.warmup_steps >= 0, f"--warmup-steps must be >= 0, got {self.warmup_steps}"),
            (self.workers >= 0, f"--workers must be >= 0, got {self.workers}"),
            (self.threads >= 0, f"--threads must be >= 0, got {self.threads}"),
            (0.0 <= self.holdout < 1.0, f"--holdout must be in [0, 1), got {self.holdout}"),
            (self.log_every >= 1, f"--log-every must be >= 1, got {self.log_every}"),
            (self.checkpoint_every >= 1, f"--checkpoint-every must be >= 1, got {self.checkpoint_every}"),
            (self.eval_batches >= 1, f"--eval-batches must be >= 1, got {self.eval_batches}"),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(message)


# Fields a resumed run may change: they alter neither the samples nor the updates of the steps already taken.
RESUMABLE_CHANGES = ("steps", "workers", "threads", "log_every", "checkpoint_every", "eval_batches")
