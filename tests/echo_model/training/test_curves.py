"""Training curves: TensorBoard event files beside metrics.jsonl, resume without duplicate steps, the PNG plot."""
from __future__ import annotations

import json

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from typer.testing import CliRunner

from cli.train import app
from echo_model.training.metrics import MetricsLog, read_metrics, trim_metrics


def scalars(run, tag):
    acc = EventAccumulator(str(run))
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def test_event_files_hold_what_metrics_jsonl_holds_and_resume_purges(tmp_path):
    log = MetricsLog(tmp_path)
    for step in range(1, 6):
        log.write({"step": step, "loss": 1.0 / step, "lr": 1e-3})
    log.close()
    assert [r["step"] for r in read_metrics(tmp_path)] == [1, 2, 3, 4, 5]
    assert [s for s, _ in scalars(tmp_path, "loss")] == [1, 2, 3, 4, 5]
    (first,) = tmp_path.glob("events.out.tfevents.*")
    first.rename(tmp_path / "events.out.tfevents.9999999999.host.99999.9")  # one that sorts after any new file
    trim_metrics(tmp_path / "metrics.jsonl", 3)  # a resume from the checkpoint at step 3
    log = MetricsLog(tmp_path)
    for step in (4, 5):
        log.write({"step": step, "loss": 10.0 + step, "lr": 1e-3})
    log.close()
    assert [r["loss"] for r in read_metrics(tmp_path)] == pytest.approx([1, 0.5, 1 / 3, 14, 15])
    steps, values = zip(*scalars(tmp_path, "loss"))
    assert steps == (1, 2, 3, 4, 5) and values == pytest.approx([1, 0.5, 1 / 3, 14, 15])


def test_plot_writes_a_png_and_refuses_a_run_without_metrics(tmp_path):
    (tmp_path / "run").mkdir()
    with open(tmp_path / "run" / "metrics.jsonl", "w") as f:
        for step in range(1, 61):
            f.write(json.dumps({"step": step, "loss": float(np.exp(-step / 20)), "rec": 0.5, "lr": 1e-3,
                                "samples_per_s": 30.0, "time_s": step * 0.1}) + "\n")
    result = CliRunner().invoke(app, ["plot", str(tmp_path / "run"), "--out", str(tmp_path / "curves.png")])
    assert result.exit_code == 0, result.output
    assert "plotted 4 curves over 60 steps" in result.output
    assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    empty = CliRunner().invoke(app, ["plot", str(tmp_path), "--out", str(tmp_path / "x.png")])
    assert empty.exit_code == 1 and empty.output.startswith("error:") and "metrics.jsonl" in empty.output
