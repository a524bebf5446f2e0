"""The Table I of echo-eval: cell rates, the means over tasks with pooled intervals, paired differences, the CSV."""
import csv

import pytest

from echo_model.policy.closed_loop import EvalConfig
from echo_model.policy.intervals import mean_interval, paired_difference, welch_difference, wilson_interval
from echo_model.policy.success_table import MEAN_TASK, Row, difference, markdown_table, summarize, write_csv

CONFIG = EvalConfig(tasks=("laptop", "fridge"), evs=(0.0, -4.0), episodes=2)
WINS = {"a": {("laptop", 0.0): [1, 1], ("laptop", -4.0): [1, 0], ("fridge", 0.0): [0, 0], ("fridge", -4.0): [1, 1]},
        "b": {("laptop", 0.0): [1, 0], ("laptop", -4.0): [0, 0], ("fridge", 0.0): [0, 1], ("fridge", -4.0): [1, 0]}}


def _done():
    return {(row, task, ev, i): {"success": bool(w)} for row, cells in WINS.items()
            for (task, ev), wins in cells.items() for i, w in enumerate(wins)}


def test_cells_means_and_pooled_intervals():
    table = summarize(_done(), ["a", "b"], CONFIG)
    assert (table[("a", "laptop", -4.0)].successes, table[("a", "laptop", -4.0)].episodes) == (1, 2)
    mean = table[("a", MEAN_TASK, 0.0)]
    assert (mean.successes, mean.episodes, mean.rate) == (2, 4, 50.0)
    assert (mean.low, mean.high) == pytest.approx(tuple(100 * v for v in wilson_interval(2, 4)))
    cell = table[("b", "fridge", -4.0)]
    assert (cell.rate, cell.low, cell.high) == pytest.approx((50.0, *(100 * v for v in wilson_interval(1, 2))))


def _points(b, a):
    diff, low, high = (100 * v for v in paired_difference(b, a))
    return f"{diff:+.1f} [{low:.1f}, {high:.1f}]"


def test_markdown_rows_and_differences_from_the_first_row():
    lines = markdown_table(_done(), ["a", "b"], CONFIG).splitlines()
    assert lines[2] == "| row | laptop N | laptop D | fridge N | fridge D | SR N | SR D |"
    assert lines[4] == "| a | 100 | 50 | 0 | 100 | 50.0 [15.0, 85.0] | 75.0 [30.1, 95.4] |"
    assert lines[5] == "| b | 50 | 0 | 50 | 50 | 50.0 [15.0, 85.0] | 25.0 [4.6, 69.9] |"
    assert "SR minus the first row's (a)" in lines[7]
    # b's episodes paired with a's (laptop 0, 1, fridge 0, 1): at EV 0 one win each way, at EV -4 a wins two more
    n_pairs = ([True, False, False, True], [True, True, False, False])
    d_pairs = ([False, False, True, False], [True, False, True, True])
    assert lines[-1] == f"| b | {_points(*n_pairs)} | {_points(*d_pairs)} |"
    assert _points(*d_pairs).startswith("-50.0")


def test_csv_holds_cells_means_and_differences(tmp_path):
    path = tmp_path / "t.csv"
    write_csv(_done(), ["a", "b"], CONFIG, path)
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 2 * 2 * 3  # rows x EVs x (2 tasks + the mean)
    first = next(r for r in rows if r["row"] == "a" and r["task"] == MEAN_TASK and r["ev"] == "-4.0")
    assert (first["successes"], first["episodes"], first["success_rate"], first["minus_first_row"]) == ("3", "4", "75.0", "")
    second = next(r for r in rows if r["row"] == "b" and r["task"] == MEAN_TASK and r["ev"] == "-4.0")
    assert float(second["minus_first_row"]) == -50.0
    assert float(second["minus_first_ci95_low"]) < -50.0 < float(second["minus_first_ci95_high"])


# Three training runs of one recipe (r0, r1, r2) and two of another (s0, s1), 4 episodes per cell, one task and EV.
POOL_CONFIG = EvalConfig(tasks=("laptop",), evs=(-4.0,), episodes=4)
POOL_WINS = {"r0": [1, 1, 0, 0], "r1": [1, 1, 1, 0], "r2": [0, 0, 0, 0], "s0": [1, 1, 1, 1], "s1": [1, 0, 1, 1],
             "x": [1, 1, 1, 0]}
R, S = Row("r x 3", ("r0", "r1", "r2")), Row("s x 2", ("s0", "s1"))


def _pool_done():
    return {(run, "laptop", -4.0, i): {"success": bool(w)}
            for run, wins in POOL_WINS.items() for i, w in enumerate(wins)}


def test_a_pooled_row_has_pooled_cells_and_an_interval_over_its_runs():
    table = summarize(_pool_done(), [R, S], POOL_CONFIG)
    cell = table[("r x 3", "laptop", -4.0)]
    assert (cell.successes, cell.episodes) == (5, 12)
    mean = table[("r x 3", MEAN_TASK, -4.0)]
    assert mean.per_run == (50.0, 75.0, 0.0)
    m, low, high = mean_interval([50.0, 75.0, 0.0])
    assert low < 0 and high > 100  # clipped to what a rate can be
    assert (mean.rate, mean.low, mean.high) == pytest.approx((m, 0.0, 100.0))
    assert mean.rate == pytest.approx(125 / 3)
    lines = markdown_table(_pool_done(), [R, S], POOL_CONFIG).splitlines()
    assert lines[4] == f"| r x 3 | 42 | {m:.1f} [0.0, 100.0] (50, 75, 0) |"
    assert "Student t interval over the runs" in lines[0]


def test_differences_between_pooled_rows_are_welch_and_against_one_run_students_t():
    between = difference(_pool_done(), S, R, ("laptop",), -4.0, 4)
    points, low, high = welch_difference([100.0, 75.0], [50.0, 75.0, 0.0])
    assert (between.points, between.low, between.high) == pytest.approx((points, max(low, -100), min(high, 100)))
    against_one = difference(_pool_done(), R, "x", ("laptop",), -4.0, 4)  # x (75 %) taken as fixed
    points, low, high = mean_interval([50.0 - 75.0, 75.0 - 75.0, 0.0 - 75.0])
    assert (against_one.points, against_one.low, against_one.high) == pytest.approx((points, max(low, -100), high))
    one_against = difference(_pool_done(), "x", R, ("laptop",), -4.0, 4)
    assert one_against.points == pytest.approx(-against_one.points)
    assert (against_one.pairs, between.pairs) == (12, 8)


def test_pooled_rows_in_the_csv(tmp_path):
    path = tmp_path / "t.csv"
    write_csv(_pool_done(), [R, S, "x"], POOL_CONFIG, path)
    rows = {(r["row"], r["task"]): r for r in csv.DictReader(path.open())}
    assert rows[("r x 3", MEAN_TASK)]["runs"] == "3" and rows[("x", MEAN_TASK)]["runs"] == "1"
    assert float(rows[("r x 3", MEAN_TASK)]["success_rate"]) == pytest.approx(41.7)
    assert float(rows[("s x 2", MEAN_TASK)]["minus_first_row"]) == pytest.approx(87.5 - 125 / 3, abs=0.05)
