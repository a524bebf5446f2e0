"""Training curves of a run: RUN/metrics.jsonl (one JSON line per logged step) and TensorBoard event files in the
run directory itself, so `tensorboard --logdir runs` shows every run under runs/.

A resumed run first drops the lines past its checkpoint (they are recomputed); its TensorBoard event file is then
written anew from the lines kept, so neither record holds a step twice.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

METRICS = "metrics.jsonl"


def trim_metrics(path: Path, last_step: int) -> None:
    """Keep the metric lines of steps <= last_step: those past the checkpoint are recomputed on resume."""
    if not path.is_file():
        return
    kept = []
    for ln in (ln for ln in path.read_text().splitlines() if ln.strip()):
        try:
            if json.loads(ln)["step"] <= last_step:
                kept.append(ln)
        except (json.JSONDecodeError, KeyError):  # a line cut short by a crash
            break
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text("".join(ln + "\n" for ln in kept))
    os.replace(tmp, path)


def read_metrics(run: Path | str) -> list[dict]:
    """Every complete line of RUN/metrics.jsonl (a last line cut short by a crash is skipped)."""
    path = Path(run) / METRICS
    rows = []
    if path.is_file():
        for ln in path.read_text().splitlines():
            try:
                rows.append(json.loads(ln))
            except json.JSONDecodeError:
                continue
    return rows


class MetricsLog:
    """Appends metric lines to RUN/metrics.jsonl and the same scalars to TensorBoard (tag "<name>", x = step).

    metrics.jsonl is the record; the TensorBoard event file is rebuilt from it when the log opens, so a resumed run
    (metrics.jsonl trimmed to its checkpoint's step by the caller) has one event file in step order. (TensorBoard
    reads a folder's event files in name order, and names hold the time in seconds, the pid and a per-process
    counter as text: a second file could sort first, and purging the old file's later steps would then go wrong.)"""

    def __init__(self, run: Path):
        from torch.utils.tensorboard import SummaryWriter  # pulls in tensorboard: only when a run logs

        run = Path(run)
        for old in run.glob("events.out.tfevents.*"):
            old.unlink()
        self._board = SummaryWriter(log_dir=str(run), flush_secs=30)
        for values in read_metrics(run):
            self._add_scalars(values)
        self._file = open(run / METRICS, "a")

    def write(self, values: dict) -> None:
        """values: {"step": int, name: float, ...}; written and flushed at once (a kill loses no finished line)."""
        self._file.write(json.dumps(values) + "\n")
        self._file.flush()
        self._add_scalars(values)

    def _add_scalars(self, values: dict) -> None:
        for name, value in values.items():
            if name != "step":
                self._board.add_scalar(name, value, values["step"])

    def close(self) -> None:
        self._file.close()
        self._board.close()
