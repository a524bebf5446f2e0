"""`echo-train pretrain` under DDP: two processes on gloo train in lockstep (kept apart from test_train.py so
the spawned processes import little)."""
from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from echo_model.recipes import recipe
from echo_model.training.config import TrainConfig
from echo_model.pretrain.model import EchoPretrainModel
from echo_model.pretrain.trainer import pretrain


@pytest.fixture(scope="module")
def dataset(dataset_factory) -> Path:
    return dataset_factory(num_episodes=3)


def weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _ddp_rank(rank: int, world: int, port: int, dataset: str, out: str, dump: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.manual_seed(1000 + rank)  # the run must not depend on a rank's own random state
    config = TrainConfig(steps=3, batch_size=4, lr=1e-3, warmup_steps=1, workers=0, threads=1, holdout=0.34,
                         eval_batches=1)
    result = pretrain([dataset], out, recipe("pretrain", "tiny").model, config, device="cpu", progress=False)
    torch.save({"weights": weights(result.model), "report": result.report}, f"{dump}/rank{rank}.pt")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_gloo_ddp_keeps_the_ranks_identical(dataset, tmp_path):
    # fork: the children start with torch already imported (spawn would spend seconds importing it again)
    mp.start_processes(_ddp_rank, args=(2, _free_port(), str(dataset), str(tmp_path / "run"), str(tmp_path)), nprocs=2,
                       start_method="fork")
    r0, r1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    init = weights(EchoPretrainModel(recipe("pretrain", "tiny").model))
    changed = 0
    for key in r0["weights"]:
        assert torch.equal(r0["weights"][key], r1["weights"][key]), key
        changed += not torch.equal(r0["weights"][key], init[key])
    assert changed > 0  # the ranks trained, in lockstep
    assert r0["report"] is not None and r1["report"] is None  # rank 0 alone evaluates and writes
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [1, 2, 3]
