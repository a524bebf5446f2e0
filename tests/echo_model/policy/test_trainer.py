"""`echo-train policy`: checkpoints, resume, the pretrained encoder, the held-out report, the CLI."""
import json
from dataclasses import replace

import pytest
import torch
from safetensors.torch import save_file
from typer.testing import CliRunner

from cli.train import app
from echo_data.store import DatasetError
from echo_data.store.synthetic import synthetic_dataset
from echo_model.encoder.weights import ENCODER
from echo_model.config_dicts import to_dict
from echo_model.training.config import TrainConfig
from echo_model.encoder.model import EventEncoder
from echo_model.policy.saved import load_policy
from echo_model.policy.trainer import build_policy, train_policy
from echo_model.recipes import policy_config
from tests.echo_model.policy.test_model import SMALL_ENCODER, small_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAIN = TrainConfig(steps=6, batch_size=4, workers=0, threads=1, warmup_steps=2, checkpoint_every=3, holdout=0.25,
                    eval_batches=2)


@pytest.fixture(scope="module")
def small_root(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("ptrain") / "ds", num_episodes=4, seed=3, num_frames=16,
                             height=32, width=32, num_keysteps=4)


@pytest.fixture(scope="module")
def encoder_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("enc")
    torch.manual_seed(11)
    encoder = EventEncoder(SMALL_ENCODER)
    save_file(encoder.state_dict(), str(run / ENCODER), metadata={"step": "5", "config": json.dumps(to_dict(SMALL_ENCODER))})
    return run


def test_train_checkpoint_and_held_out_report(small_root, encoder_run, tmp_path):
    config = small_config("full")
    result = train_policy([small_root], tmp_path / "run", config, TRAIN, encoder_run=encoder_run, device="cpu",
                          progress=False)
    assert result.step == 6
    lines = [json.loads(ln) for ln in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [ln["step"] for ln in lines] == list(range(1, 7)) and all("foresight" in ln for ln in lines)
    report = json.loads((tmp_path / "run" / "heldout.json").read_text())
    assert report["samples"] > 0 and set(report) == {"samples", "policy", "mean action"}
    model, step = load_policy(tmp_path / "run")
    assert step == 6
    for key, value in result.model.state_dict().items():
        assert torch.equal(model.state_dict()[key], value)
    pretrained = EventEncoder(SMALL_ENCODER)
    pretrained.load_state_dict(stored_encoder(encoder_run))
    for key, value in pretrained.state_dict().items():  # the foresight target stays the pretrained copy
        assert torch.equal(model.foresight_target.state_dict()[key], value)
    assert not torch.equal(model.encoder.stem[0].down.weight, pretrained.stem[0].down.weight)  # the encoder trains
    assert model.action_std.ne(1.0).any()  # normalisation statistics are part of the checkpoint


def stored_encoder(run):
    from safetensors.torch import load_file
    return load_file(str(run / ENCODER))


@pytest.mark.parametrize("variant", ["rgb+event", "full"])
def test_a_frozen_encoder_keeps_its_pretrained_weights_while_the_rest_trains(small_root, encoder_run, tmp_path,
                                                                               variant):
    config = replace(small_config(variant), freeze_encoder=True)
    result = train_policy([small_root], tmp_path / "run", config, TRAIN, encoder_run=encoder_run, device="cpu",
                          progress=False)
    start = build_policy(config, encoder_run)
    encoder = stored_encoder(encoder_run)
    for key, value in result.model.encoder.state_dict().items():
        assert torch.equal(value, encoder[key]), key
    assert not torch.equal(result.model.event_proj.weight, start.event_proj.weight)  # the policy around it trains
    trained = sum(p.numel() for p in result.model.parameters() if p.requires_grad)
    assert trained == sum(p.numel() for n, p in start.named_parameters()
                          if p.requires_grad and not n.startswith("encoder."))
    model, _ = load_policy(tmp_path / "run")  # the flag is part of the run
    assert model.config.freeze_encoder and not any(p.requires_grad for p in model.encoder.parameters())


def test_an_rgb_policy_has_no_encoder_to_freeze():
    with pytest.raises(ValueError, match="--freeze-encoder: variant 'rgb'"):
        policy_config("tiny", "rgb", freeze_encoder=True)


def test_resume_ends_where_an_uninterrupted_run_does(small_root, tmp_path):
    config = small_config("no-pretrained-encoder")
    whole = train_policy([small_root], tmp_path / "whole", config, TRAIN, device="cpu", progress=False)
    first = TrainConfig(**{**to_dict(TRAIN), "steps": 3})
    train_policy([small_root], tmp_path / "split", config, first, device="cpu", progress=False)
    older = json.loads((tmp_path / "split" / "run.json").read_text())  # as written before event_drop existed
    del older["model"]["event_drop"]
    (tmp_path / "split" / "run.json").write_text(json.dumps(older))
    with pytest.raises(DatasetError, match="already holds a run"):
        train_policy([small_root], tmp_path / "split", config, TRAIN, device="cpu", progress=False)
    resumed = train_policy([small_root], tmp_path / "split", config, TRAIN, device="cpu", resume=True, progress=False)
    assert resumed.step == 6
    for key, value in whole.model.state_dict().items():
        torch.testing.assert_close(resumed.model.state_dict()[key], value, rtol=0, atol=1e-6)
    steps = [json.loads(ln)["step"] for ln in (tmp_path / "split" / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 7))
    with pytest.raises(DatasetError, match="other settings"):
        train_policy([small_root], tmp_path / "split", small_config("rgb"), TRAIN, device="cpu", resume=True,
                     progress=False)


def test_encoder_requirements(encoder_run, tmp_path):
    with pytest.raises(ValueError, match="--encoder"):
        build_policy(small_config("full"), None)
    model = build_policy(small_config("rgb+event"), encoder_run)
    for key, value in stored_encoder(encoder_run).items():
        assert torch.equal(model.encoder.state_dict()[key], value)
    with pytest.raises(DatasetError, match="not a checkpoint of echo-train policy"):
        save_file({"x": torch.zeros(1)}, str(tmp_path / "checkpoint.safetensors"), metadata={"step": "1"})
        load_policy(tmp_path)
    with pytest.raises(DatasetError, match="no checkpoint .train one with echo-train policy"):
        load_policy(tmp_path / "nothing")


def test_cli_trains_and_reports_user_errors(tmp_path):
    root = synthetic_dataset(tmp_path / "ds", num_episodes=3, seed=1, num_frames=12, height=64, width=64,
                             num_keysteps=4)
    runner = CliRunner()
    ok = runner.invoke(app, ["policy", str(root), "--out", str(tmp_path / "run"), "--variant", "rgb", "--steps", "2",
                             "--batch-size", "2", "--workers", "0", "--threads", "1", "--holdout", "0.34",
                             "--eval-batches", "1", "--device", "cpu"])
    assert ok.exit_code == 0, ok.output
    assert "trained policy 'rgb' 2 steps" in ok.output and "| mean action |" in ok.output
    bad = runner.invoke(app, ["policy", str(root), "--out", str(tmp_path / "r2"), "--variant", "nope"])
    assert bad.exit_code == 2 and "unknown variant 'nope'" in bad.output
    missing = runner.invoke(app, ["policy", str(root), "--out", str(tmp_path / "r3"), "--variant", "full"])
    assert missing.exit_code == 2 and "--encoder" in missing.output
    again = runner.invoke(app, ["policy", str(root), "--out", str(tmp_path / "run"), "--variant", "rgb"])
    assert again.exit_code == 1 and again.output.startswith("error:") and "--resume" in again.output
    assert "Traceback" not in again.output


def test_a_run_finds_its_moved_datasets_by_fingerprint(tmp_path):
    from cli.evaluate import app as eval_app
    from echo_model.policy.closed_loop import open_run

    root = synthetic_dataset(tmp_path / "data" / "ds", num_episodes=2, seed=6, num_frames=12, height=32, width=32,
                             num_keysteps=3)
    run = tmp_path / "runs" / "rgb"
    train_policy([root], run, small_config("rgb"), TrainConfig(**{**to_dict(TRAIN), "steps": 1, "holdout": 0.0}),
                 device="cpu", progress=False)
    record = json.loads((run / "run.json").read_text())
    assert record["datasets"][0]["path"] == "../../data/ds" and len(record["datasets"][0]["fingerprint"]) == 16
    assert open_run(run, "cpu").datasets[0].root == run / "../../data/ds"
    moved = tmp_path / "moved"
    root.rename(moved)
    with pytest.raises(DatasetError, match="--data"):
        open_run(run, "cpu")
    assert open_run(run, "cpu", data=[moved]).datasets[0].root == moved
    result = CliRunner().invoke(eval_app, ["run", str(run), "--task", "laptop", "--episodes", "1",
                                           "--out", str(tmp_path / "t.md")])
    assert result.exit_code == 1 and result.output.startswith("error:") and "--data DIR" in result.output
