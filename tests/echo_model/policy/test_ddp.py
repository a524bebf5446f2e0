"""`echo-train policy` under DDP: two gloo processes train in lockstep, the frozen foresight copy included."""
from __future__ import annotations

import json
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import save_file

from echo_data.store.synthetic import synthetic_dataset
from echo_model.encoder.weights import ENCODER
from echo_model.config_dicts import to_dict
from echo_model.training.config import TrainConfig
from echo_model.encoder.model import EventEncoder
from echo_model.policy.trainer import train_policy
from tests.echo_model.policy.test_model import SMALL_ENCODER, small_config


def _rank(rank: int, world: int, port: int, dataset: str, encoder: str, out: str, dump: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.manual_seed(1000 + rank)  # the run must not depend on a rank's own random state
    config = TrainConfig(steps=3, batch_size=4, lr=1e-3, warmup_steps=1, workers=0, threads=1, holdout=0.34,
                         eval_batches=1)
    result = train_policy([dataset], out, small_config("full"), config, encoder_run=encoder, device="cpu",
                          progress=False)
    weights = {k: v.detach().clone() for k, v in result.model.state_dict().items()}
    torch.save({"weights": weights, "report": result.report}, f"{dump}/rank{rank}.pt")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def encoder_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("ddpenc")
    torch.manual_seed(5)
    save_file(EventEncoder(SMALL_ENCODER).state_dict(), str(run / ENCODER),
              metadata={"step": "1", "config": json.dumps(to_dict(SMALL_ENCODER))})
    return run


def test_two_process_gloo_ddp_keeps_the_ranks_identical(encoder_run, tmp_path):
    dataset = synthetic_dataset(tmp_path / "ds", num_episodes=3, seed=4, num_frames=12, height=32, width=32,
                                num_keysteps=4)
    mp.start_processes(_rank, args=(2, _free_port(), str(dataset), str(encoder_run), str(tmp_path / "run"),
                                    str(tmp_path)), nprocs=2, start_method="fork")
    r0, r1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    for key in r0["weights"]:
        assert torch.equal(r0["weights"][key], r1["weights"][key]), key
    torch.manual_seed(5)
    encoder = EventEncoder(SMALL_ENCODER)
    for key, value in encoder.state_dict().items():
        assert torch.equal(r0["weights"][f"foresight_target.{key}"], value)  # frozen on every rank
    assert not torch.equal(r0["weights"]["encoder.stem.0.down.weight"], encoder.stem[0].down.weight)
    assert r0["report"] is not None and r1["report"] is None  # rank 0 alone evaluates and writes
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [1, 2, 3]
