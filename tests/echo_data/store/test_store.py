"""Format v1: round trips, plain zarr/pyarrow readability, event windows, resume, stages, schemas."""
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import zarr

from echo_data.store import Dataset, DatasetError, DatasetWriter, StageConflict
from echo_data.store.arrays import array_chunks, array_metadata, write_array, write_chunk
from echo_data.store.export_schemas import schema_files
from echo_data.store.stages import begin_stage, shard_has_stage, write_shard_array
from echo_data.store.synthetic import synthetic_config, synthetic_dataset, synthetic_episode
from echo_data.store.validate import validate_dataset

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("syn") / "ds", num_episodes=4, seed=3, episodes_per_shard=2)


def test_round_trip_is_bit_identical(dataset):
    ds = Dataset(dataset)
    assert ds.episode_ids == [0, 1, 2, 3]
    for eid in ds.episode_ids:
        want = synthetic_episode(eid, 3)
        ep = ds.episode(eid)
        assert np.array_equal(ep.rgb(), want.rgb)
        assert np.array_equal(ep.t_us, want.t_us)
        got = ep.all_events()
        for k in "txyp":
            assert getattr(got, k).dtype == getattr(want.events, k).dtype
            assert np.array_equal(getattr(got, k), getattr(want.events, k))
        steps = ep.steps
        assert np.array_equal(np.stack(steps.column("eef_pos").to_numpy(zero_copy_only=False)), want.eef_pos)
        assert np.array_equal(np.stack(steps.column("joints").to_numpy(zero_copy_only=False)), want.joints)
        assert np.array_equal(np.stack(steps.column("action").to_numpy(zero_copy_only=False)), want.action)
        ks = ep.keysteps
        assert ks.column("frame").to_pylist() == want.keystep_frame.tolist()
        assert ks.column("gripper_command").to_pylist() == want.keystep_gripper.tolist()
        assert sum(ks.column("event_count").to_pylist()) == int(np.sum(want.events.t < want.t_us[want.keystep_frame[-1]]))


def test_readable_with_plain_zarr_and_pyarrow(dataset):
    """A fresh interpreter that imports only zarr and pyarrow reads a shard and finds the same events."""
    code = f"""
import json, sys, zarr, pyarrow.parquet as pq
g = zarr.open_group({str(dataset / 'shards' / 'shard-00001' / 'arrays.zarr')!r}, mode='r')
steps = pq.read_table({str(dataset / 'shards' / 'shard-00001' / 'steps.parquet')!r})
ks = pq.read_table({str(dataset / 'shards' / 'shard-00001' / 'keysteps.parquet')!r})
t = g['events/t'][:]; p = g['events/p'][:]
print(json.dumps({{"echo": any(m.startswith('echo_data') for m in sys.modules), "rgb": list(g['rgb'].shape),
    "n": int(t.shape[0]), "psum": int(p.astype('int64').sum()), "tsum": int(t.sum()), "steps": steps.num_rows,
    "keysteps": ks.num_rows, "offsets_last": int(g['frame_event_offsets'][-1])}}))
"""
    out = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    e2, e3 = synthetic_episode(2, 3), synthetic_episode(3, 3)
    n = len(e2.events) + len(e3.events)
    assert out["echo"] is False
    assert out["rgb"] == [80, 64, 64, 3] and out["steps"] == 80 and out["keysteps"] == 10
    assert out["n"] == n and out["offsets_last"] == n
    assert out["psum"] == int(e2.events.p.sum(dtype=np.int64) + e3.events.p.sum(dtype=np.int64))
    assert out["tsum"] == int(e2.events.t.sum() + e3.events.t.sum())


@pytest.mark.parametrize("dtype", ["uint8", "int8", "uint16", "int64", "float16", "float32"])
def test_arrays_are_written_as_zarr_writes_them(tmp_path, dtype):
    """Our zarr.json is zarr 3.1's for the same array with the crc32c codec (groups included), our chunk files are
    zarr's byte for byte (the edge chunk padded, each with its CRC-32C), and writing the chunks on threads gives the
    same files."""
    from zarr.codecs import Crc32cCodec

    shape = (10, 3, 2)
    data = (np.arange(60).reshape(shape) % 100 - 20).astype(dtype)
    ref = zarr.open_group(str(tmp_path / "ref.zarr"), mode="w", zarr_format=3)
    ref.create_array("a/b", shape=shape, dtype=dtype, chunks=(4, 3, 2), compressors=[Crc32cCodec()], filters=None,
                     fill_value=0, attributes={"k": 1})[:] = data
    meta = {n: json.loads((tmp_path / "ref.zarr" / n).read_text()) for n in ("zarr.json", "a/zarr.json", "a/b/zarr.json")}
    assert array_metadata(shape, dtype, 4, {"k": 1}) == meta["a/b/zarr.json"]
    write_array(tmp_path / "ours.zarr", "a/b", data, 4, {"k": 1})
    with ThreadPoolExecutor(2) as pool:  # as the shard writer does
        list(pool.map(lambda job: write_chunk(*job), array_chunks(tmp_path / "threads.zarr", "a/b", data, 4, {"k": 1})))
    for name, want in meta.items():
        assert json.loads((tmp_path / "ours.zarr" / name).read_text()) == want
    got = zarr.open_array(str(tmp_path / "ours.zarr" / "a/b"), mode="r")
    assert np.array_equal(got[:], data) and dict(got.attrs) == {"k": 1}
    files = sorted(p.relative_to(tmp_path / "ours.zarr") for p in (tmp_path / "ours.zarr").rglob("*") if p.is_file())
    assert len(files) == 6  # 2 groups, the array, 3 chunks
    assert all((tmp_path / "ours.zarr" / f).read_bytes() == (tmp_path / "threads.zarr" / f).read_bytes() for f in files)
    chunks = [f for f in files if f.name != "zarr.json"]
    assert all((tmp_path / "ours.zarr" / f).read_bytes() == (tmp_path / "ref.zarr" / f).read_bytes() for f in chunks)


def test_event_windows_match_brute_force(dataset):
    ep = Dataset(dataset).episode(3)
    ref = synthetic_episode(3, 3).events
    rng = np.random.default_rng(0)
    end = int(ep.t_us[-1]) + 50_000
    for t0, t1 in [(0, 1), (0, end), (end - 10, end + 100), (-100, 3), (50_000, 50_000)] + \
            [tuple(sorted(rng.integers(-1000, end + 1000, 2))) for _ in range(50)]:
        got = ep.events(int(t0), int(t1))
        m = (ref.t >= t0) & (ref.t < t1)
        assert np.array_equal(got.t, ref.t[m]) and np.array_equal(got.x, ref.x[m])
        assert np.array_equal(got.y, ref.y[m]) and np.array_equal(got.p, ref.p[m])
    f = ep.frame_events(5, 9)
    m = (ref.t >= ep.t_us[5]) & (ref.t < ep.t_us[9])
    assert np.array_equal(f.t, ref.t[m])


def test_valid_and_info_counts(dataset):
    assert validate_dataset(dataset) == []
    from echo_data.store.info import dataset_summary

    s = dataset_summary(dataset)
    eps = [synthetic_episode(i, 3) for i in range(4)]
    assert (s["episodes"], s["frames"], s["keysteps"]) == (4, 160, 20)
    assert s["events"] == sum(len(e.events) for e in eps)
    assert s["duration_s"] == pytest.approx(4 * 40 * 0.05)
    assert s["shards"] == 2 and s["bytes"] > 4 * 40 * 64 * 64 * 3


def test_rerun_skips_finished_episodes(tmp_path):
    root = synthetic_dataset(tmp_path / "ds", num_episodes=2, seed=1)
    before = {p.name: p.stat().st_mtime_ns for p in (root / "shards").iterdir()}
    writer = DatasetWriter(root, synthetic_config(1, 40, 64, 64, 5), (64, 64), (64, 64))
    assert writer.pending([0, 1, 2, 3]) == [2, 3]
    synthetic_dataset(root, num_episodes=4, seed=1)
    after = {p.name: p.stat().st_mtime_ns for p in (root / "shards").iterdir()}
    assert {k: after[k] for k in before} == before and len(after) == 4
    assert Dataset(root).episode_ids == [0, 1, 2, 3] and validate_dataset(root) == []


def test_other_config_is_refused(tmp_path):
    root = synthetic_dataset(tmp_path / "ds", num_episodes=1, seed=1)
    with pytest.raises(DatasetError, match="dataset.json.*seed differ"):
        DatasetWriter(root, synthetic_config(2, 40, 64, 64, 5), (64, 64), (64, 64))


def test_stage_records_resume_conflict_and_overwrite(tmp_path):
    root = synthetic_dataset(tmp_path / "ds", num_episodes=2, seed=1)
    ds = Dataset(root)
    record = begin_stage(root, "toy", {"scale": 2}, {"toy/values": "keysteps"})
    assert not shard_has_stage(ds.shards[0].path, "toy", record)
    write_shard_array(ds.shards[0].path, "toy/values", np.arange(5, dtype=np.int16) * 2, 4, record)
    assert shard_has_stage(ds.shards[0].path, "toy", record)
    problems = validate_dataset(root)
    assert len(problems) == 1 and "shard-00001" in str(problems[0]) and "toy" in str(problems[0])
    write_shard_array(ds.shards[1].path, "toy/values", np.arange(5, dtype=np.int16), (4,), record)
    assert validate_dataset(root) == []
    assert np.array_equal(Dataset(root).episode(0).stage_rows("toy/values"), np.arange(5) * 2)
    assert begin_stage(root, "toy", {"scale": 2}, {"toy/values": "keysteps"}) == record
    with pytest.raises(StageConflict, match="scale.*--overwrite"):
        begin_stage(root, "toy", {"scale": 3}, {"toy/values": "keysteps"})
    new = begin_stage(root, "toy", {"scale": 3}, {"toy/values": "keysteps"}, overwrite=True)
    assert not (ds.shards[0].path / "arrays.zarr" / "toy" / "values").exists()
    assert not shard_has_stage(ds.shards[0].path, "toy", new)
    write_shard_array(ds.shards[0].path, "toy/values", np.zeros(4, np.int16), 4, new)
    assert any("4 rows, expected one per keystep (5)" in str(p) for p in validate_dataset(root))


def test_bad_episodes_are_refused_before_writing(tmp_path):
    ep = synthetic_episode(0, 0)
    ep.keystep_frame = ep.keystep_frame[::-1].copy()
    writer = DatasetWriter(tmp_path / "ds", synthetic_config(0, 40, 64, 64, 5), (64, 64), (64, 64))
    with pytest.raises(ValueError, match="keystep_frame"):
        writer.write_shard([ep])
    assert not list((tmp_path / "ds" / "shards").iterdir())


@pytest.mark.parametrize("fault, message", [
    ("order", "episode 1: events must be sorted by t"), ("start", "episode 1: events start before the first frame"),
    ("sensor", "episode 1: event coordinates outside the 64x64 sensor"), ("polarity", "episode 1: event polarity must"),
    (None, None),
])
def test_events_are_checked_chunk_by_chunk(tmp_path, monkeypatch, fault, message):
    """Events are checked a chunk at a time as they are written: a fault right at a chunk edge, or in the last
    chunk, is found and names its episode; the drop in t where a shard's second episode starts is no fault."""
    from echo_data.store import layout

    chunk = 4099
    monkeypatch.setattr(layout, "EVENT_CHUNK", chunk)
    eps = [synthetic_episode(0, 0), synthetic_episode(1, 0)]
    ev = eps[1].events
    assert len(eps[0].events) % chunk and len(ev) > 10 * chunk  # episode 1 starts inside a chunk
    edge = chunk * (len(ev) // (2 * chunk)) - len(eps[0].events) % chunk  # a chunk's first row, counted in the shard
    if fault == "order":
        ev.t[edge] = ev.t[edge - 1] - 1  # the first row of a chunk before the last of the one before
    elif fault == "start":
        ev.t[0] = eps[1].t_us[0] - 1
    elif fault == "sensor":
        ev.x[-1] = 64
    elif fault == "polarity":
        ev.p[edge] = 0
    writer = DatasetWriter(tmp_path / "ds", synthetic_config(0, 40, 64, 64, 5), (64, 64), (64, 64), episodes_per_shard=2)
    if fault is None:
        writer.write_shard(eps)
        got = Dataset(tmp_path / "ds").episode(1).all_events()
        assert all(np.array_equal(getattr(got, k), getattr(ev, k)) for k in "txyp")
        return
    with pytest.raises(ValueError, match=message):
        writer.write_shard(eps)
    assert not list((tmp_path / "ds" / "shards").iterdir())


def test_schema_files_are_in_sync():
    for name, text in schema_files().items():
        assert (ROOT / "schemas" / name).read_text() == text, f"regenerate with: python -m echo_data.store.export_schemas schemas"
