"""The Table I of `echo-eval run`: success rates per task x EV cell, the mean over tasks per EV, 95% intervals.

Cells: successes out of episodes, with Wilson's interval. Mean (the paper's SR column): the mean of the task
rates; its interval is Wilson's over the row's pooled episodes of that EV. With the same number of episodes in every
cell the pooled rate is that mean, and treating the pooled episodes as one binomial sample is conservative: the
variance of the mean of task rates is mean_t p_t (1 - p_t) / (T n), never more than p (1 - p) / (T n) of the pooled
rate p. Differences from the first row: every episode of a row is paired with the first row's episode on the same
seed, and the mean over tasks of (this row - first row) gets Agresti-Min's interval over the pooled pairs.

A row can pool several training runs of one recipe (a `Row` whose `runs` differ only in the training seed): its
cells pool their episodes, its mean is the mean of the runs' means with Student's t interval over the runs, and its
difference from a first row that pools runs too is Welch's t interval between the two rows' runs (both clipped to
what a rate can be: [0, 100] and [-100, 100]). These intervals cover the spread between training runs, which the
episode intervals above do not; where only one side pools runs, the other is taken as fixed and the interval is
Student's t over the differences of each run from it.

Outcomes come as `done`: (run, task, ev, episode) -> {"success": bool, ...}, the lines of the evaluation log.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from echo_model.policy.intervals import mean_interval, paired_difference, welch_difference, wilson_interval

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
class Row:
    """A table row: the runs (their labels in the log) whose episodes it pools; several runs of one recipe that
    differ only in the training seed, or one run."""

    name: str
    runs: tuple[str, ...]


def as_row(row: Row | str) -> Row:
    """A run label alone is a row of that one run."""
    return row if isinstance(row, Row) else Row(row, (row,))


@dataclass(frozen=True)
class Rate:
    """A success rate (%) with its 95% interval (%); successes and episodes it came from; `per_run`: the rate of
    each of the row's runs where it pools several (empty otherwise)."""

    successes: int
    episodes: int
    rate: float
    low: float
    high: float
    per_run: tuple[float, ...] = ()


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


def _task_mean(done: dict[tuple, dict], run: str, tasks: tuple[str, ...], ev: float, episodes: int) -> float:
    """One run's mean over `tasks` of its cell rates (%); nan where a task has no episode of the run."""
    rates = [cell_rate(sum(won), len(won)).rate
             for won in (list(outcomes(done, run, task, ev, episodes).values()) for task in tasks)]
    return math.nan if any(math.isnan(r) for r in rates) else float(np.mean(rates))


def summarize(done: dict[tuple, dict], rows: list[Row | str], layout: Layout) -> dict[tuple[str, str, float], Rate]:
    """(row, task, ev) -> Rate of every cell (pooled over the row's runs), and (row, MEAN_TASK, ev) -> the mean over
    tasks with its interval (see the module doc); the mean is nan where a task of that EV has no episode of a run."""
    table = {}
    for row in map(as_row, rows):
        for ev in layout.evs:
            ev = float(ev)
            pooled = [0, 0]
            for task in layout.tasks:
                won = [w for run in row.runs for w in outcomes(done, run, task, ev, layout.episodes).values()]
                table[(row.name, task, ev)] = cell_rate(sum(won), len(won))
                pooled[0] += sum(won)
                pooled[1] += len(won)
            per_run = tuple(_task_mean(done, run, layout.tasks, ev, layout.episodes) for run in row.runs)
            if any(math.isnan(r) for r in per_run):
                table[(row.name, MEAN_TASK, ev)] = Rate(*pooled, math.nan, math.nan, math.nan)
            elif len(row.runs) > 1:
                mean, low, high = mean_interval(per_run)
                table[(row.name, MEAN_TASK, ev)] = Rate(*pooled, mean, max(0.0, low), min(100.0, high),
                                                        per_run=per_run)
            else:
                pooled_rate = cell_rate(*pooled)
                table[(row.name, MEAN_TASK, ev)] = Rate(*pooled, per_run[0], pooled_rate.low, pooled_rate.high)
    return table


def difference(done: dict[tuple, dict], row: Row | str, reference: Row | str, tasks: tuple[str, ...], ev: float,
               episodes: int) -> Difference:
    """`row` minus `reference` over the tasks where every run of both ran episodes (see the module doc for the
    interval); `pairs`: the paired episodes of two single runs, else the episodes of `row` on those tasks."""
    row, reference = as_row(row), as_row(reference)
    common = tuple(t for t in tasks if all(outcomes(done, r, t, ev, episodes) for r in (*row.runs, *reference.runs)))
    if len(row.runs) == len(reference.runs) == 1:
        a, b = [], []
        for task in common:
            mine, theirs = outcomes(done, row.runs[0], task, ev, episodes), outcomes(done, reference.runs[0], task, ev,
                                                                                      episodes)
            paired = sorted(mine.keys() & theirs.keys())
            a += [mine[i] for i in paired]
            b += [theirs[i] for i in paired]
        points, low, high = (100.0 * v for v in paired_difference(a, b))
        return Difference(common, len(a), points, low, high)
    if not common:
        return Difference((), 0, math.nan, math.nan, math.nan)
    mine = [_task_mean(done, r, common, ev, episodes) for r in row.runs]
    theirs = [_task_mean(done, r, common, ev, episodes) for r in reference.runs]
    if len(theirs) == 1 or len(mine) == 1:
        signed = [m - theirs[0] for m in mine] if len(theirs) == 1 else [mine[0] - t for t in theirs]
        points, low, high = mean_interval(signed)
    else:
        points, low, high = welch_difference(mine, theirs)
    pairs = sum(len(outcomes(done, r, t, ev, episodes)) for r in row.runs for t in common)
    return Difference(common, pairs, points, max(-100.0, low), min(100.0, high))


def ev_name(ev: float) -> str:
    return EV_NAMES.get(float(ev), f"EV{ev:g}")


def _interval(low: float, high: float) -> str:
    return f"[{low:.1f}, {high:.1f}]"


def _cell(rate: Rate, episodes: int) -> str:
    """"–" for a cell without episodes, "44 (n=9)" for one with fewer than the table's."""
    if rate.episodes == 0:
        return "–"
    return f"{rate.rate:.0f}" if rate.episodes >= episodes else f"{rate.rate:.0f} (n={rate.episodes})"


def _mean(m: Rate) -> str:
    """"37.5 [18.0, 48.6]"; a pooled row's adds its runs' rates: "37.5 [12.0, 63.0] (31, 44, 38)"."""
    if math.isnan(m.rate):
        return "–"
    runs = f" ({', '.join(f'{r:.0f}' for r in m.per_run)})" if m.per_run else ""
    return f"{m.rate:.1f} {_interval(m.low, m.high)}{runs}"


def markdown_table(done: dict[tuple, dict], rows: list[Row | str], layout: Layout) -> str:
    """Rows x (task x EV rates (%), then SR per EV with its 95% interval); below it, every other row's SR minus
    the first row's with its 95% interval. A row evaluated on some tasks only shows "–" in the others and
    in SR, and its difference is over the tasks both rows ran (named). Rows pooling several runs: see the module
    doc; the header says which intervals are which."""
    rows = [as_row(r) for r in rows]
    table = summarize(done, rows, layout)
    evs = [float(e) for e in layout.evs]
    pooling = [r for r in rows if len(r.runs) > 1]
    head = [f"{t} {ev_name(e)}" for t in layout.tasks for e in evs] + [f"SR {ev_name(e)}" for e in evs]
    caption = (f"Success rate (%) over {layout.episodes} episodes per cell (seeds from --seed {layout.seed}); "
               f"N = EV 0, D = EV -4. SR: mean over the tasks, [95% Wilson interval over its pooled episodes].")
    if pooling:
        caption += (" A row of k training runs (x k) pools their episodes in its cells; its SR is the mean of the "
                    "runs' SRs, [95% Student t interval over the runs], (each run's SR).")
    lines = [caption, "", "| row | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for row in rows:
        values = [_cell(table[(row.name, t, e)], layout.episodes * len(row.runs)) for t in layout.tasks for e in evs]
        values += [_mean(table[(row.name, MEAN_TASK, e)]) for e in evs]
        lines.append(f"| {row.name} | " + " | ".join(values) + " |")
    if len(rows) > 1:
        how = ("[95% interval over the paired episodes (same seeds), Agresti-Min; between rows of several training "
               "runs, Welch's t over the runs; between one such row and a single run, Student's t over the "
               "differences of its runs]" if pooling else
               "[95% interval over the paired episodes (same seeds), Agresti-Min]")
        lines += ["", f"SR minus the first row's ({rows[0].name}), percentage points, {how}:", "",
                  "| row | " + " | ".join(f"SR {ev_name(e)} - first" for e in evs) + " |", "|---" * (len(evs) + 1) + "|"]
        for row in rows[1:]:
            diffs = [difference(done, row, rows[0], layout.tasks, e, layout.episodes) for e in evs]
            lines.append(f"| {row.name} | " + " | ".join(_difference(d, layout.tasks) for d in diffs) + " |")
    return "\n".join(lines)


def _difference(d: Difference, tasks: tuple[str, ...]) -> str:
    if not d.pairs or math.isnan(d.points):
        return "–"
    where = "" if d.tasks == tuple(tasks) else f" ({', '.join(d.tasks)})"
    return f"{d.points:+.1f} {_interval(d.low, d.high)}{where}"


CSV_COLUMNS = ["row", "runs", "task", "ev", "successes", "episodes", "success_rate", "ci95_low", "ci95_high",
               "paired_episodes", "minus_first_row", "minus_first_ci95_low", "minus_first_ci95_high"]


def _number(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.1f}"


def write_csv(done: dict[tuple, dict], rows: list[Row | str], layout: Layout, path: Path) -> None:
    """One line per cell and one per row's mean (task `mean`, pooled counts): the row's number of training `runs`,
    rate and 95% interval (%, empty without episodes), and the difference from the first row (percentage points,
    over `paired_episodes`; empty on the first row's lines). Intervals as in the Markdown table."""
    rows = [as_row(r) for r in rows]
    table = summarize(done, rows, layout)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for row in rows:
            for ev in (float(e) for e in layout.evs):
                for task in (*layout.tasks, MEAN_TASK):
                    r = table[(row.name, task, ev)]
                    line = [row.name, len(row.runs), task, ev, r.successes, r.episodes, _number(r.rate),
                            _number(r.low), _number(r.high)]
                    if row != rows[0]:
                        d = difference(done, row, rows[0], layout.tasks if task == MEAN_TASK else (task,), ev,
                                       layout.episodes)
                        line += [d.pairs, _number(d.points), _number(d.low), _number(d.high)]
                    else:
                        line += ["", "", "", ""]
                    w.writerow(line)
