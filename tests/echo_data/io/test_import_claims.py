"""Imports at once into one dataset share the recordings through the writers' shard claims: every recording is read
by one run only and stored exactly once."""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

from echo_data.io.importer import ImportConfig, import_recordings
from echo_data.io.recording import TopicChoice
from echo_data.store import Dataset
from echo_data.store.synthetic import synthetic_episode
from echo_data.store.validate import validate_dataset
from echo_data.store.writer import shard_claim
from tests.echo_data.io.test_mcap import CONFIG, write_recording

# Each process waits until both have started, so that the two imports run at the same time.
IMPORT = """
import json, sys, time
from pathlib import Path
from echo_data.io.importer import ImportConfig, import_recordings
out, ready, me, *inputs = sys.argv[1:]
(Path(ready) / me).touch()
while len(list(Path(ready).iterdir())) < 2:
    time.sleep(0.005)
r = import_recordings([Path(p) for p in inputs], Path(out), ImportConfig(gripper_joint="finger"), progress=False)
print(json.dumps({"written": r.episodes_written, "skipped": r.episodes_skipped}))
"""


def recordings(folder: Path, n: int) -> list[Path]:
    """n MCAP recordings of different synthetic episodes (12 frames each)."""
    paths = []
    for i in range(n):
        ep = synthetic_episode(0, seed=20 + i, num_frames=12, height=32, width=48)
        paths += write_recording([folder / f"rec{i}.mcap"], ep, ep.events)
    return paths


def stored_sources(out: Path) -> list[str]:
    ds = Dataset(out)
    return [row["source"] for row in sorted(ds.episodes.to_pylist(), key=lambda r: r["episode"])]


def test_two_imports_at_once_store_every_recording_once(tmp_path):
    paths = recordings(tmp_path, 6)
    out, ready = tmp_path / "ds", tmp_path / "ready"
    ready.mkdir()
    runs = [subprocess.Popen([sys.executable, "-c", IMPORT, str(out), str(ready), name, *map(str, paths)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name in ("a", "b")]
    results = []
    for run in runs:
        stdout, stderr = run.communicate(timeout=300)
        assert run.returncode == 0, stderr
        results.append(json.loads(stdout.splitlines()[-1]))
    a, b = (set(r["written"]) for r in results)
    assert not a & b, f"recordings imported by both runs: {sorted(a & b)}"
    assert a | b == set(range(6))
    for r, other in zip(results, (b, a)):
        assert set(r["skipped"]) == other  # what the other run imported, this one left alone
    assert stored_sources(out) == [f"mcap:rec{i}.mcap" for i in range(6)]
    assert validate_dataset(out) == []


def test_an_import_passes_over_a_claimed_recording_and_comes_back_to_it(tmp_path):
    """Recording 1 is held by another run: this run imports 0 and 2 first, then waits for the claim, and imports 1
    itself because its holder let go without storing it (as a killed run does)."""
    paths = recordings(tmp_path, 3)
    out = tmp_path / "ds"
    result = {}
    worker = threading.Thread(target=lambda: result.update(run=import_recordings(paths, out, CONFIG, progress=False)))
    with shard_claim(out, 1) as mine:
        assert mine
        worker.start()
        deadline = time.monotonic() + 120
        while not (out / "imports" / "input-0002.json").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
        assert sorted(p.name for p in (out / "shards").glob("shard-*")) == ["shard-00000", "shard-00002"]
    worker.join(120)
    assert result["run"].episodes_written == [0, 2, 1]
    assert stored_sources(out) == [f"mcap:rec{i}.mcap" for i in range(3)]


def test_imports_split_by_a_topic_take_turns(tmp_path):
    """With --split-topic an input's episode ids follow from the inputs before it, so a run cannot pass over a
    claimed input: it waits for the claim (storing nothing meanwhile), then goes on."""
    paths = []
    for i in range(2):
        ep = synthetic_episode(0, seed=7 + i, num_frames=12, height=32, width=48)
        paths += write_recording([tmp_path / f"split{i}.mcap"], ep, ep.events, markers_us=[0, int(ep.t_us[6])])
    cfg = ImportConfig(gripper_joint="finger", topics=TopicChoice(split="/episode_start"))
    out = tmp_path / "ds"
    result = {}
    worker = threading.Thread(target=lambda: result.update(run=import_recordings(paths, out, cfg, progress=False)))
    with shard_claim(out, 0):
        worker.start()
        time.sleep(0.5)
        assert worker.is_alive() and not list((out / "shards").glob("shard-*"))
    worker.join(120)
    assert result["run"].episodes_written == [0, 1, 2, 3]
    assert stored_sources(out) == ["mcap:split0.mcap"] * 2 + ["mcap:split1.mcap"] * 2
