"""Crash safety (SIGKILL mid-shard) and one clear error line for bad input."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.store import Dataset
from echo_data.store.synthetic import synthetic_dataset
from echo_data.store.validate import validate_dataset
from echo_data.viz.panels import STRIP_HEIGHT
from tests.echo_data.store.chunks import read_chunk, write_chunk_values

WRITE = "from echo_data.store.synthetic import synthetic_dataset; synthetic_dataset({root!r}, num_episodes=5, seed=7, num_frames=120)"


def test_sigkill_mid_shard_loses_nothing_and_rerun_completes(tmp_path):
    root = tmp_path / "ds"
    child = subprocess.Popen([sys.executable, "-c", WRITE.format(root=str(root))])
    shards = root / "shards"
    deadline = time.time() + 120
    while time.time() < deadline:  # wait until the second shard is being built, then kill the writer
        if shards.is_dir() and any(p.name.startswith(".shard-00001.tmp-") for p in shards.iterdir()):
            break
        time.sleep(0.0005)
    child.send_signal(signal.SIGKILL)
    child.wait()
    visible = sorted(p.name for p in shards.iterdir() if not p.name.startswith("."))
    assert visible == ["shard-00000"]
    assert validate_dataset(root) == []
    assert Dataset(root).episode_ids == [0]

    subprocess.run([sys.executable, "-c", WRITE.format(root=str(root))], check=True)
    assert sorted(p.name for p in shards.iterdir()) == [f"shard-{i:05d}" for i in range(5)]
    assert Dataset(root).episode_ids == [0, 1, 2, 3, 4]
    assert validate_dataset(root) == []


@pytest.fixture()
def dataset(tmp_path):
    return synthetic_dataset(tmp_path / "ds", num_episodes=2, seed=5)


def _run(*args):
    """Exit code and the lines printed; for validate only its problem lines (stdout), not the stderr summary."""
    result = CliRunner().invoke(app, [str(a) for a in args])
    text = result.stdout if args[0] == "validate" else result.output
    return result.exit_code, text.strip().splitlines()


def test_missing_directory(tmp_path):
    code, lines = _run("info", tmp_path / "nope")
    assert code == 1 and len(lines) == 1 and lines[0].startswith(f"error: {tmp_path / 'nope'}: no such dataset directory")


def test_other_format_version(dataset):
    meta = json.loads((dataset / "dataset.json").read_text())
    meta["version"] = 2
    (dataset / "dataset.json").write_text(json.dumps(meta))
    code, lines = _run("info", dataset)
    assert code == 1 and len(lines) == 1 and "dataset.json: format version 2" in lines[0]
    code, lines = _run("validate", dataset)
    assert code == 1 and "dataset.json: format version 2, this toolkit reads version 1" in lines[0]


def test_truncated_parquet(dataset):
    path = dataset / "shards" / "shard-00001" / "keysteps.parquet"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    code, lines = _run("validate", dataset)
    assert code == 1 and lines == [f"{path}: {len(data) // 2} bytes, shard.json records {len(data)} (truncated or "
                                   "overwritten; delete the shard directory and rerun the command that wrote it)"]
    code, lines = _run("view", dataset, "--episode", 1, "--out", dataset / "x.png")
    assert code == 1 and len(lines) == 1 and lines[0].startswith(f"error: {path}: unreadable parquet")


def test_offsets_that_do_not_match_events(dataset):
    off = dataset / "shards" / "shard-00000" / "arrays.zarr" / "frame_event_offsets"
    chunk = off / "c" / "0"
    values = read_chunk(chunk, np.int64)
    values[7] += 3
    write_chunk_values(chunk, values)
    code, lines = _run("validate", dataset)
    assert code == 1 and len(lines) == 1
    assert lines[0] == f"{off}: episode 0: frame 7 offset {values[7]} does not match the event times (expected {values[7] - 3})"


def test_events_outside_the_sensor(dataset):
    chunk = dataset / "shards" / "shard-00000" / "arrays.zarr" / "events" / "x" / "c" / "0"
    values = read_chunk(chunk, np.uint16)
    values[10] = 64
    write_chunk_values(chunk, values)
    code, lines = _run("validate", dataset)
    assert code == 1 and lines == [f"{chunk.parents[2]}: event coordinates outside the 64x64 sensor (max x 64, y 63)"]


def test_view_writes_contact_sheet_and_info_json(dataset, tmp_path):
    import cv2

    code, _ = _run("view", dataset, "--episode", 1, "--out", tmp_path / "sheet.png", "--scale", 1)
    image = cv2.imread(str(tmp_path / "sheet.png"))
    assert code == 0 and image.shape == (STRIP_HEIGHT + 5 * (64 + STRIP_HEIGHT), 2 * 64, 3)  # legend, 5 captioned rows
    code, lines = _run("info", dataset, "--json")
    summary = json.loads("\n".join(lines))
    assert code == 0 and summary["episodes"] == 2 and summary["groups"][0]["task"] == "synthetic"
    code, lines = _run("view", dataset, "--episode", 9, "--out", tmp_path / "x.png")
    assert code == 1 and "no episode 9" in lines[0] and "episodes here: 0-1" in lines[0]
