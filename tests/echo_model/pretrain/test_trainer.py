"""`echo-train pretrain`: runs, checkpoints, exact resume after a crash, DDP on gloo, the held-out report, the CLI."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors import safe_open
from typer.testing import CliRunner

import echo_model.training.engine as train_module
from cli.evaluate import app as eval_app
from cli.train import app as train_app
from echo_model.encoder.weights import load_encoder
from echo_model.pretrain.saved import load_pretrain_model
from echo_model.recipes import recipe
from echo_model.training.config import TrainConfig
from echo_data.loader import split_episodes
from echo_model.pretrain.samples import PretrainSamples
from echo_model.training.loop import StreamBatches
from echo_model.pretrain.heldout import format_report
from echo_model.training.loop import batch_to_device
from echo_model.pretrain.model import motion_weights, reconstruction_loss
from echo_model.pretrain.trainer import pretrain


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(dataset_factory) -> Path:
    return dataset_factory(num_episodes=5)


def config(**kw) -> TrainConfig:
    base = dict(steps=6, batch_size=4, lr=1e-3, warmup_steps=2, workers=0, threads=1, holdout=0.2,
                checkpoint_every=100, eval_batches=2)
    return TrainConfig(**{**base, **kw})


def weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def metric_steps(run: Path) -> list[int]:
    return [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_a_run_writes_checkpoint_encoder_metrics_and_report(dataset, tmp_path):
    run = tmp_path / "run"
    result = pretrain([dataset], run, recipe("pretrain", "tiny").model, config(), progress=False)
    assert result.step == 6 and torch.isfinite(torch.tensor(result.loss))
    assert metric_steps(run) == [1, 2, 3, 4, 5, 6]
    line = json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])
    assert set(line) >= {"loss", "rec", "rec_rev", "var", "mdc", "lr", "samples_per_s"}
    record = json.loads((run / "run.json").read_text())
    assert record["train_episodes"] == [[0, 1, 2, 3]] and record["heldout_episodes"] == [[4]]
    with safe_open(str(run / "checkpoint.safetensors"), "pt") as f:
        assert f.metadata()["step"] == "6"
        assert json.loads(f.metadata()["config"])["encoder"]["dim"] == 64
    encoder = load_encoder(run)
    volume = torch.randn(2, 6, 64, 64)
    with torch.no_grad():
        assert torch.allclose(encoder(volume), result.model.eval().encoder(volume), atol=1e-6)
    report = json.loads((run / "heldout.json").read_text())
    assert report == result.report and report["samples"] == 4  # held-out episode 4: 4 keystep pairs
    assert "held-out L_rec" in result.summary and str(run) in result.summary


def test_resume_after_a_crash_ends_where_an_uninterrupted_run_does(dataset, tmp_path, monkeypatch):
    straight = pretrain([dataset], tmp_path / "straight", recipe("pretrain", "tiny").model, config(), progress=False)

    run = tmp_path / "crashed"
    real_save = train_module.save_checkpoint

    def save_then_die(out, step, *args):
        if step == 5:
            raise RuntimeError("killed")
        real_save(out, step, *args)

    monkeypatch.setattr(train_module, "save_checkpoint", save_then_die)
    with pytest.raises(RuntimeError, match="killed"):
        pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=5, checkpoint_every=3), progress=False)
    monkeypatch.setattr(train_module, "save_checkpoint", real_save)
    assert metric_steps(run) == [1, 2, 3, 4, 5]  # logged past the last checkpoint (step 3)
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"step": 6, "lo')  # a line cut short by the crash

    resumed = pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=6, checkpoint_every=3), resume=True,
                       progress=False)
    assert resumed.step == 6
    assert metric_steps(run) == [1, 2, 3, 4, 5, 6]
    a, b = weights(straight.model), weights(resumed.model)
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-6), key
    lines = lambda r: [json.loads(x)["loss"] for x in (r / "metrics.jsonl").read_text().splitlines()]  # noqa: E731
    assert lines(run) == pytest.approx(lines(tmp_path / "straight"), rel=1e-5)


def test_existing_runs_are_not_overwritten_and_resume_checks_the_settings(dataset, tmp_path):
    run = tmp_path / "run"
    pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=2), progress=False)
    with pytest.raises(Exception, match="--resume"):
        pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=2), progress=False)
    with pytest.raises(Exception, match=r"train\.lr"):
        pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=4, lr=5e-4), resume=True, progress=False)
    with pytest.raises(Exception, match="model"):
        pretrain([dataset], run, recipe("pretrain", "paper").model, config(steps=4), resume=True, progress=False)
    longer = pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=4), resume=True, progress=False)
    assert longer.step == 4 and metric_steps(run) == [1, 2, 3, 4]


def test_the_report_compares_against_copy_and_the_untrained_warp_is_copy(dataset, tmp_path):
    result = pretrain([dataset], tmp_path / "run", recipe("pretrain", "tiny").model, config(steps=0), progress=False)
    report = result.report
    assert report["warp only"] == pytest.approx(report["copy"])  # zero-initialised warp head: W = u_t
    _, held = split_episodes([dataset], 0.2)
    samples = PretrainSamples(held, seed=0, shuffle=False)
    batch = batch_to_device(torch.utils.data.default_collate([samples[p] for p in range(4)]), torch.device("cpu"))
    w = motion_weights(batch["u_t"], batch["u_next"], 1e-6)
    copy = reconstruction_loss(batch["u_t"], batch["u_next"], w, 0.1).item()
    assert report["copy"]["rec"] == pytest.approx(copy, rel=1e-5)
    assert 0.0 <= report["mdc_accuracy_active"] <= 1.0 and 0.0 <= report["mdc_accuracy_all"] <= 1.0
    table = format_report(report)
    assert "| copy |" in table and "| warp only |" in table and "| model |" in table and "MDC accuracy" in table


def test_warp_only_variant_trains(dataset, tmp_path):
    from dataclasses import replace

    result = pretrain([dataset], tmp_path / "run", replace(recipe("pretrain", "tiny").model, variant="warp"),
                      config(steps=3), progress=False)
    assert not hasattr(result.model, "synthesis")
    assert result.report["model"] == pytest.approx(result.report["warp only"])
    model, step = load_pretrain_model(tmp_path / "run")
    assert step == 3 and model.config.variant == "warp"


def test_batches_on_two_ranks_partition_the_global_batch():
    both = [a + b for a, b in zip(StreamBatches(2, 0, 2, 0, 2), StreamBatches(2, 0, 2, 1, 2))]
    assert both == list(StreamBatches(4, 0, 2))


def test_cli_pretrain_and_eval(dataset, tmp_path):
    runner = CliRunner()
    run = tmp_path / "cli-run"
    args = ["pretrain", str(dataset), "--out", str(run), "--steps", "3", "--batch-size", "4", "--workers", "2",
            "--threads", "1", "--warmup-steps", "1", "--eval-batches", "1"]
    result = runner.invoke(train_app, args)
    assert result.exit_code == 0, result.output
    assert "0.14M parameters" in result.output and "| copy |" in result.output and "pretrained 3 steps" in result.output
    again = runner.invoke(train_app, args)
    assert again.exit_code == 1 and again.output.startswith("error: ") and "--resume" in again.output
    evaluated = runner.invoke(eval_app, ["pretrain", str(run)])
    assert evaluated.exit_code == 0 and "| warp only |" in evaluated.output


@pytest.mark.parametrize("args, code, words", [
    (["--recipe", "huge"], 2, "unknown pretrain recipe 'huge'"),
    (["--recipe", "tinny"], 2, "did you mean 'tiny'?"),
    (["--batch-size", "1"], 2, "--batch-size"),
    (["--variant", "synthesis"], 2, "--variant"),
    (["--device", "tpu"], 2, "--device"),
])
def test_cli_bad_flags_are_one_clear_error(dataset, tmp_path, args, code, words):
    result = CliRunner().invoke(train_app, ["pretrain", str(dataset), "--out", str(tmp_path / "r"), "--steps", "1",
                                            "--workers", "0", *args])
    assert result.exit_code == code and words in result.output
    assert "Traceback" not in result.output


def test_cli_missing_dataset_and_missing_features(tmp_path):
    from echo_data.store.synthetic import synthetic_dataset

    result = CliRunner().invoke(train_app, ["pretrain", str(tmp_path / "nope"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 1 and "error: " in result.output and "nope" in result.output
    bare = synthetic_dataset(tmp_path / "bare", num_episodes=2)
    result = CliRunner().invoke(train_app, ["pretrain", str(bare), "--out", str(tmp_path / "r2"), "--workers", "0"])
    assert result.exit_code == 1 and "cache-teacher" in result.output and "Traceback" not in result.output


def test_a_corrupt_checkpoint_is_one_error_line_naming_the_file(dataset, tmp_path):
    run = tmp_path / "run"
    pretrain([dataset], run, recipe("pretrain", "tiny").model, config(steps=1), progress=False)
    (run / "checkpoint.safetensors").write_bytes(b"not a checkpoint")
    result = CliRunner().invoke(train_app, ["pretrain", str(dataset), "--out", str(run), "--steps", "2",
                                            "--batch-size", "4", "--lr", "1e-3", "--warmup-steps", "2",
                                            "--workers", "0", "--threads", "1", "--holdout", "0.2",
                                            "--checkpoint-every", "100", "--eval-batches", "2", "--resume"])
    assert result.exit_code == 1 and "checkpoint.safetensors: unreadable checkpoint" in result.output
    assert "Traceback" not in result.output
