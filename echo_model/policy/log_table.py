"""Table I from an evaluation log alone: rows named on the command line, each pooling the episodes of the runs it
lists by name, so that runs whose directories are gone (every run of one recipe over several makings of its data)
still make one row. Cells, means and intervals as `echo-eval run` writes them (echo_model.policy.success_table)."""
from __future__ import annotations

import difflib
import re
from pathlib import Path

from echo_model.policy.closed_loop import eval_seeds, read_log, write_tables
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.success_table import Row


def parse_row(spec: str) -> tuple[str, tuple[str, ...]]:
    """"full=full-s0,full-s1" -> ("full", ("full-s0", "full-s1")); a bare run name is a row of that run alone. Runs
    are split at commas not followed by a space, so a whole label ("a-s0 (rgb, step 3000)") stays one run."""
    name, sep, runs = spec.partition("=")
    runs = tuple(r.strip() for r in re.split(r",(?! )", runs if sep else name) if r.strip())
    if not name.strip() or not runs:
        raise ValueError(f"--row {spec!r}: write NAME=RUN[,RUN...], e.g. full=full-s0,full-s1")
    return name.strip(), runs


def log_rows(done: dict[tuple, dict], specs: list[tuple[str, tuple[str, ...]]]) -> list[Row]:
    """Rows of the logged runs, each run given by its directory name (the log's row label up to " (") or, where
    the log holds that run under several labels (other steps, --requery-frames, --noise-scale), by its whole label;
    a row of k runs is named "NAME x k"."""
    labels: dict[str, set[str]] = {}
    for label, *_ in done:
        labels.setdefault(label.split(" (")[0], set()).add(label)
        labels.setdefault(label, set()).add(label)
    rows = []
    for name, runs in specs:
        for run in runs:
            if run not in labels:
                near = difflib.get_close_matches(run, labels, n=3)
                hint = f"; did you mean {', '.join(near)}?" if near else "; the log holds none of that name"
                raise ValueError(f"--row {name}: no run {run!r} in the log{hint}")
            if len(labels[run]) > 1:
                raise ValueError(f"--row {name}: the log holds {run!r} as {', '.join(map(repr, sorted(labels[run])))}"
                                 f"; give the whole label")
        rows.append(Row(name if len(runs) == 1 else f"{name} x {len(runs)}",
                        tuple(next(iter(labels[r])) for r in runs)))
    return rows


def write_log_tables(log: Path, specs: list[tuple[str, tuple[str, ...]]], layout: EvalConfig, out: Path) -> str:
    """Write `out` (Markdown) and the CSV beside it from the episodes of `log` on the layout's seeds; returns the
    Markdown."""
    out = Path(out)
    if out.suffix.lower() != ".md":
        raise ValueError(f"--out {out}: name the Markdown table, e.g. results.md (the .csv goes beside it)")
    if not Path(log).is_file():
        raise ValueError(f"{log}: no such evaluation log (the .jsonl that echo-eval run writes)")
    done = read_log(Path(log), eval_seeds(layout))
    rows = log_rows(done, specs)
    out.parent.mkdir(parents=True, exist_ok=True)
    return write_tables(done, rows, layout, out)
