"""The flags that split a stage over machines (a SLURM array, a Ray job): one definition for every stage."""
from __future__ import annotations

import typer

NUM_SHARDS = typer.Option(1, "--num-shards", help="split the work over this many machines (e.g. a SLURM array's size)")
SHARD_INDEX = typer.Option(0, "--shard-index", help="which part of the split this machine does, 0..K-1 "
                                                    "(e.g. $SLURM_ARRAY_TASK_ID)")
