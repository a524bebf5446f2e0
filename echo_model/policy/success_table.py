"""The Table I of `echo-eval run`: success rates per task x EV cell, the mean over tasks per EV, 95% intervals.

Cells: successes out of episodes, with Wilson's interval. Mean (the paper's SR column): the mean of the task
rates; its interval is Wilson's over the row's pooled episodes of that EV. With the same number of episodes in every
cell the pooled rate is that mean, and treating the pooled episodes as one binomial sample is conservative: the
variance of the mean of task rates is mean_t p_t (1 - p_t) / (T n), never more than p (1 - p) / (T n) of the pooled
rate p. Differences from the first row: every episode of a row is paired with the first row's episode on the same
seed, and the mean over tasks of (this row - first row) gets Agresti-Min's interval over the pooled pairs.

Outcomes come as `done`: (row, task, ev, episode) -> {"success": bool, ...}, the lines of the evaluation log.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from echo_model.policy.intervals import paired_difference, wilson_interval

EV_NAMES = {0.0: "N", -4.0: "D"}
MEAN_TASK = "mean"  # the task column of the mean rows in the CSV


class Layout(Protocol):
    """What a table covers (an echo_model.policy.eval_config.EvalConfig): its columns (tasks x evs), `episodes`
    per cell and the evaluation `seed`."""

    tasks: tuple[str, ...]
    evs: tuple[float, ...]
    episodes: int
    seed: int


@dataclass(frozen=True)
class Rate:
    """A success rate (%) with its 95% interval (%); successes and episodes it came from."""

    successes: int
    episodes: int
    rate: float
    low: float
    high: float


@dataclass(frozen=True)
class Difference:
    """A row's mean minus the first row's (percentage points) over `pairs` paired episodes of `tasks`, with its 95%
    interval."""

    tasks: tuple[str, ...]
    pairs: int
    points: float
    low: float
    high: float


def outcomes(done: dict[tuple, dict], row: str, task: str, ev: float, episodes: int) -> dict[int, bool]:
    """Episode index -> success of one cell, for the first `episodes` episodes that are in `done`."""
    return {i: bool(done[(row, task, float(ev), i)]["success"]) for i in range(episodes)
            if (row, task, float(ev), i) in done}


def cell_rate(successes: int, episodes: int) -> Rate:
    low, high = wilson_interval(successes, episodes)
    rate = 100.0 * successes / episodes if episodes else math.nan
    return Rate(successes, episodes, rate, 100.0 * low, 100.0 * high)


def summarize(done: dict[tuple, dict], rows: list[str], layout: Layout) -> dict[tuple[str, str, float], Rate]:
    """(row, task, ev) -> Rate of every cell, and (row, MEAN_TASK, ev) -> the mean over tasks with the pooled
    interval (see the module doc); the mean is nan where a task of that EV has no episode of the row."""
    table = {}
    for row in rows:
        for ev in layout.evs:
            ev = float(ev)
            pooled = [0, 0]
            for task in layout.tasks:
                won = list(outcomes(done, row, task, ev, layout.episodes).values())
                table[(row, task, ev)] = cell_rate(sum(won), len(won))
                pooled[0] += sum(won)
                pooled[1] += len(won)
            rates = [table[(row, t, ev)].rate for t in layout.tasks]
            if any(math.isnan(r) for r in rates):
                table[(row, MEAN_TASK, ev)] = Rate(*pooled, math.nan, math.nan, math.nan)
            else:
                pooled_rate = cell_rate(*pooled)
                table[(row, MEAN_TASK, ev)] = Rate(*pooled, float(np.mean(rates)), pooled_rate.low, pooled_rate.high)
    return table


def difference(done: dict[tuple, dict], row: str, reference: str, tasks: tuple[str, ...], ev: float,
               episodes: int) -> Difference:
    """`row` minus `reference` over the episodes both ran, pooled over those of `tasks` where both ran some."""
    a, b, common = [], [], []
    for task in tasks:
        mine, theirs = outcomes(done, row, task, ev, episodes), outcomes(done, reference, task, ev, episodes)
        paired = sorted(mine.keys() & theirs.keys())
        if paired:
            common.append(task)
        a += [mine[i] for i in paired]
        b += [theirs[i] for i in paired]
    points, low, high = paired_difference(a, b)
    return Difference(tuple(common), len(a), 100.0 * points, 100.0 * low, 100.0 * high)


def ev_name(ev: float) -> str:
    return EV_NAMES.get(float(ev), f"EV{ev:g}")


def _interval(low: float, high: float) -> str:
    return f"[{low:.1f}, {high:.1f}]"


def _cell(rate: Rate, episodes: int) -> str:
    """"–" for a cell without episodes, "44 (n=9)" for one with fewer than the table's."""
    if rate.episodes == 0:
        return "–"
    return f"{rate.rate:.0f}" if rate.episodes >= episodes else f"{rate.rate:.0f} (n={rate.episodes})"


def markdown_table(done: dict[tuple, dict], rows: list[str], layout: Layout) -> str:
    """Rows x (task x EV rates (%), then SR per EV with its 95% interval); below it, every other row's SR minus
    the first row's with its paired 95% interval. A row evaluated on some tasks only shows "–" in the others and
    in SR, and its difference is over the tasks both rows ran (named)."""
    table = summarize(done, rows, layout)
    evs = [float(e) for e in layout.evs]
    head = [f"{t} {ev_name(e)}" for t in layout.tasks for e in evs] + [f"SR {ev_name(e)}" for e in evs]
    lines = [f"Success rate (%) over {layout.episodes} episodes per cell (seeds from --seed {layout.seed}); "
             f"N = EV 0, D = EV -4. SR: mean over the tasks, [95% Wilson interval over its pooled episodes].",
             "", "| row | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for row in rows:
        values = [_cell(table[(row, t, e)], layout.episodes) for t in layout.tasks for e in evs]
        means = [table[(row, MEAN_TASK, e)] for e in evs]
        values += ["–" if math.isnan(m.rate) else f"{m.rate:.1f} {_interval(m.low, m.high)}" for m in means]
        lines.append(f"| {row} | " + " | ".join(values) + " |")
    if len(rows) > 1:
        lines += ["", f"SR minus the first row's ({rows[0]}), percentage points, [95% interval over the paired "
                      f"episodes (same seeds), Agresti-Min]:", "",
                  "| row | " + " | ".join(f"SR {ev_name(e)} - first" for e in evs) + " |", "|---" * (len(evs) + 1) + "|"]
        for row in rows[1:]:
            diffs = [difference(done, row, rows[0], layout.tasks, e, layout.episodes) for e in evs]
            lines.append(f"| {row} | " + " | ".join(_difference(d, layout.tasks) for d in diffs) + " |")
    return "\n".join(lines)


def _difference(d: Difference, tasks: tuple[str, ...]) -> str:
    if not d.pairs:
        return "–"
    where = "" if d.tasks == tuple(tasks) else f" ({', '.join(d.tasks)})"
    return f"{d.points:+.1f} {_interval(d.low, d.high)}{where}"


CSV_COLUMNS = ["row", "task", "ev", "successes", "episodes", "success_rate", "ci95_low", "ci95_high",
               "paired_episodes", "minus_first_row", "minus_first_ci95_low", "minus_first_ci95_high"]


def _number(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.1f}"


def write_csv(done: dict[tuple, dict], rows: list[str], layout: Layout, path: Path) -> None:
    """One line per cell and one per row's mean (task `mean`, pooled counts): rate and 95% interval (%, empty
    without episodes), and the paired difference from the first row (percentage points, over `paired_episodes`;
    empty on the first row's lines)."""
    table = summarize(done, rows, layout)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for row in rows:
            for ev in (float(e) for e in layout.evs):
                for task in (*layout.tasks, MEAN_TASK):
                    r = table[(row, task, ev)]
                    line = [row, task, ev, r.successes, r.episodes, _number(r.rate), _number(r.low), _number(r.high)]
                    if row != rows[0]:
                        d = difference(done, row, rows[0], layout.tasks if task == MEAN_TASK else (task,), ev,
                                       layout.episodes)
                        line += [d.pairs, _number(d.points), _number(d.low), _number(d.high)]
                    else:
                        line += ["", "", "", ""]
                    w.writerow(line)
