"""`echo-eval table`: rows that pool logged runs by name, from the log alone."""
import csv
import json

import pytest
from typer.testing import CliRunner

from cli.evaluate import app
from echo_model.policy.closed_loop import eval_seeds
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.intervals import mean_interval
from echo_model.policy.log_table import parse_row, write_log_tables

LAYOUT = EvalConfig(tasks=("laptop", "fridge"), evs=(-4.0,), episodes=4, seed=1000, baselines=False)
WINS = {"a-s0": (3, 1), "a-s1": (4, 2), "b-s0": (0, 1)}  # successes of 4 on laptop, fridge


def _log(path):
    seeds = eval_seeds(LAYOUT)
    with open(path, "w") as f:
        for run, wins in WINS.items():
            for task, won in zip(LAYOUT.tasks, wins):
                for i in range(LAYOUT.episodes):
                    f.write(json.dumps({"row": f"{run} (rgb, step 3)", "task": task, "ev": -4.0, "episode": i,
                                        "seed": seeds[i], "success": i < won}) + "\n")
        f.write('{"row": "a-s0 (rgb, step 3)", "task": "lap')  # a last line cut short by a crash
    return path


def test_a_row_pools_the_named_runs_and_compares_with_the_first(tmp_path):
    log = _log(tmp_path / "log.jsonl")
    text = write_log_tables(log, [parse_row("a=a-s0,a-s1"), parse_row("b-s0")], LAYOUT, tmp_path / "t.md")
    # a-s0: (75 + 25) / 2 = 50, a-s1: (100 + 50) / 2 = 75; pooled cells laptop 7/8, fridge 3/8
    mean, low, high = mean_interval([50.0, 75.0])
    assert mean == 62.5 and low < 0 and high > 100  # two runs: Student's t with one degree of freedom, clipped
    assert "| a x 2 | 88 | 38 | 62.5 [0.0, 100.0] (50, 75) |" in text
    assert "| b-s0 | 0 | 25 | 12.5 [" in text
    assert "| b-s0 | -50.0 [" in text  # 12.5 against the runs' 50 and 75, Student's t over the two differences
    with open(tmp_path / "t.csv") as f:
        means = {r["row"]: r for r in csv.DictReader(f) if r["task"] == "mean"}
    assert means["a x 2"]["runs"] == "2" and float(means["a x 2"]["success_rate"]) == 62.5
    assert (means["a x 2"]["successes"], means["a x 2"]["episodes"]) == ("10", "16")


def test_unknown_runs_and_bad_rows_are_named(tmp_path):
    log = _log(tmp_path / "log.jsonl")
    runner = CliRunner()
    bad = runner.invoke(app, ["table", str(log), "--task", "laptop", "--ev", "-4", "--episodes", "4",
                              "--row", "a=a-s0,a-s2", "--out", str(tmp_path / "t.md")])
    assert bad.exit_code == 2 and "--row a: no run 'a-s2' in the log; did you mean" in bad.output
    ok = runner.invoke(app, ["table", str(log), "--task", "laptop", "--ev", "-4", "--episodes", "4",
                             "--row", "a=a-s0,a-s1", "--out", str(tmp_path / "t.md")])
    assert ok.exit_code == 0 and "| a x 2 | 88 |" in ok.output
    missing = runner.invoke(app, ["table", str(tmp_path / "none.jsonl"), "--task", "laptop", "--row", "a-s0"])
    assert missing.exit_code == 2 and "no such evaluation log" in missing.output
    with pytest.raises(ValueError, match="write NAME=RUN"):
        parse_row("a=")
    with open(log, "a") as f:  # the same run evaluated again with another setting: its name alone is ambiguous
        f.write("\n" + json.dumps({"row": "a-s0 (rgb, step 3, noise x0)", "task": "laptop", "ev": -4.0, "episode": 0,
                                   "seed": eval_seeds(LAYOUT)[0], "success": True}) + "\n")
    with pytest.raises(ValueError, match=r"the log holds 'a-s0' as 'a-s0 \(rgb, step 3\)', 'a-s0 \(rgb, step 3, no"):
        write_log_tables(log, [parse_row("a-s0")], LAYOUT, tmp_path / "t.md")
    text = write_log_tables(log, [parse_row("a=a-s0 (rgb, step 3)")], LAYOUT, tmp_path / "t.md")
    assert "| a | 75 | 25 | 50.0 [" in text
