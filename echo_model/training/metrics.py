"""Training curves of a run: RUN/metrics.jsonl (one JSON line per logged step) and TensorBoard event files in the
run directory itself, so `tensorboard --logdir runs` shows every run under runs/.

A resumed run first drops the lines past its checkpoint (they are recomputed) and tells TensorBoard to purge its
points past that step, so neither record holds a step twice.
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
    `start`: the step a resumed run continues from (TensorBoard's points after it are purged)."""

    def __init__(self, run: Path, start: int):
        from torch.utils.tensorboard import SummaryWriter  # pulls in tensorboard: only when a run logs

        self._file = open(Path(run) / METRICS, "a")
        self._board = SummaryWriter(log_dir=str(run), purge_step=start + 1 if start else None, flush_secs=30)

    def write(self, values: dict) -> None:
        """values: {"step": int, name: float, ...}; written and flushed at once (a kill loses no finished line)."""
        self._file.write(json.dumps(values) + "\n")
        self._file.flush()
        for name, value in values.items():
            if name != "step":
                self._board.add_scalar(name, value, values["step"])

    def close(self) -> None:
        self._file.close()
        self._board.close()
