"""`echo-data validate`: every check of format v1, reported as one problem per line with the file it concerns."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from echo_data.store import layout
from echo_data.store.errors import DatasetError
from echo_data.store.metadata import has_rgb, read_dataset_json
from echo_data.store.reader import Shard
from echo_data.store.stages import HASH_ATTR, STAGE_ATTR
from echo_data.store.tables import EPISODES_SCHEMA, IMU_SCHEMA, KEYSTEPS_SCHEMA, STEPS_SCHEMA, TRIGGERS_SCHEMA


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def validate_dataset(root: Path | str) -> list[Problem]:
    """All problems found in the dataset at root (empty when it is valid)."""
    root = Path(root)
    try:
        meta = read_dataset_json(root)
    except DatasetError as exc:
        return [Problem(exc.path, exc.message + (f" ({exc.fix})" if exc.fix else ""))]
    problems: list[Problem] = []
    seen: dict[int, str] = {}
    tables = []
    all_readable = True
    for path in sorted(layout.shards_dir(root).glob("shard-*")):
        shard_problems, episodes = _check_shard(Shard(path), meta)
        problems += shard_problems
        all_readable &= episodes is not None
        if episodes is not None:
            tables.append(episodes)
            for eid in episodes.column("episode").to_pylist():
                if eid in seen:
                    problems.append(Problem(path, f"episode {eid} is also stored in {seen[eid]}"))
                seen[eid] = path.name
    if all_readable:  # the index can only be compared with shards that could be read
        problems += _check_episodes_table(root, tables)
    return problems


def _check_episodes_table(root: Path, shard_tables) -> list[Problem]:
    import pyarrow as pa

    path = root / layout.EPISODES_PARQUET
    fix = "rebuild it with `echo-data reindex DIR`"
    if not path.is_file():
        return [Problem(path, f"missing ({fix})")]
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - any parquet failure is reported, not raised
        return [Problem(path, f"unreadable parquet: {exc} ({fix})")]
    derived = (pa.concat_tables(shard_tables) if shard_tables else EPISODES_SCHEMA.empty_table()).sort_by("episode")
    if not table.schema.equals(EPISODES_SCHEMA, check_metadata=False) or not table.equals(derived):
        return [Problem(path, f"does not match the shards' episodes.parquet ({fix})")]
    return []


def _read_table(path: Path, schema, problems: list[Problem]):
    if not path.is_file():
        problems.append(Problem(path, "missing (the shard is incomplete: delete it and rerun)"))
        return None
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001
        problems.append(Problem(path, f"unreadable parquet: {exc} (truncated or corrupt: delete the shard and rerun)"))
        return None
    missing = [f.name for f in schema if f.name not in table.schema.names]
    wrong = [f.name for f in schema if f.name in table.schema.names and not table.schema.field(f.name).type.equals(f.type)]
    if missing or wrong:
        problems.append(Problem(path, f"columns missing {missing} or of the wrong type {wrong} (see schemas/)"))
        return None
    return table


def _check_shard(shard: Shard, meta: dict):
    problems: list[Problem] = []
    p = shard.path
    steps = _read_table(p / layout.STEPS_PARQUET, STEPS_SCHEMA, problems)
    keysteps = _read_table(p / layout.KEYSTEPS_PARQUET, KEYSTEPS_SCHEMA, problems)
    episodes = _read_table(p / layout.SHARD_EPISODES_PARQUET, EPISODES_SCHEMA, problems)
    try:
        shard_meta = shard.meta
        if shard_meta.get("config_hash") != meta["config_hash"]:
            problems.append(Problem(p / layout.SHARD_JSON, "written with another creation config than dataset.json records"))
    except (OSError, ValueError) as exc:
        problems.append(Problem(p / layout.SHARD_JSON, f"missing or unreadable ({exc})"))
    if steps is None or keysteps is None or episodes is None:
        return problems, None
    zroot = p / layout.ARRAYS_ZARR
    rgb = has_rgb(meta)
    names = ((layout.RGB,) if rgb else ()) + (layout.EVENTS_T, layout.EVENTS_X, layout.EVENTS_Y, layout.EVENTS_P,
                                              layout.FRAME_EVENT_OFFSETS)
    absent = [n for n in names if not shard.has_array(n)]
    if not rgb and shard.has_array(layout.RGB):
        problems.append(Problem(zroot / layout.RGB, "an rgb array in a dataset whose frame_clock says it has no RGB"))
    if absent:
        problems.append(Problem(zroot, f"arrays missing: {absent}"))
        return problems, episodes
    a = {n: shard.array(n) for n in names}
    F, K = steps.num_rows, keysteps.num_rows
    H, W = meta["rgb_size"]
    He, We = meta["event_size"]
    if rgb and (a[layout.RGB].shape != (F, H, W, 3) or a[layout.RGB].dtype != np.uint8):
        problems.append(Problem(zroot / layout.RGB, f"shape {a[layout.RGB].shape} {a[layout.RGB].dtype}, expected ({F}, {H}, {W}, 3) uint8"))
    dtypes = {layout.EVENTS_T: np.int64, layout.EVENTS_X: np.uint16, layout.EVENTS_Y: np.uint16, layout.EVENTS_P: np.int8,
              layout.FRAME_EVENT_OFFSETS: np.int64}
    for n, dt in dtypes.items():
        if a[n].dtype != dt or len(a[n].shape) != 1:
            problems.append(Problem(zroot / n, f"{a[n].dtype} {a[n].shape}, expected 1-D {np.dtype(dt)}"))
    n_events = len(a[layout.EVENTS_T])
    if any(len(a[n]) != n_events for n in (layout.EVENTS_X, layout.EVENTS_Y, layout.EVENTS_P)):
        problems.append(Problem(zroot / "events", "events/t, x, y, p have different lengths"))
        return problems, episodes
    offsets = a[layout.FRAME_EVENT_OFFSETS].read()
    off_path = zroot / layout.FRAME_EVENT_OFFSETS
    if len(offsets) != F + 1:
        problems.append(Problem(off_path, f"{len(offsets)} entries for {F} frames, expected {F + 1}"))
        return problems, episodes
    if offsets[0] != 0 or offsets[-1] != n_events or np.any(np.diff(offsets) < 0):
        problems.append(Problem(off_path, f"offsets must rise from 0 to the {n_events} events stored (found {offsets[0]}..{offsets[-1]})"))
        return problems, episodes

    t, x, y, pol = (a[n].read() for n in (layout.EVENTS_T, layout.EVENTS_X, layout.EVENTS_Y, layout.EVENTS_P))
    if n_events and (x.max() >= We or y.max() >= He):
        problems.append(Problem(zroot / "events", f"event coordinates outside the {We}x{He} sensor (max x {x.max()}, y {y.max()})"))
    if n_events and not np.all((pol == 1) | (pol == -1)):
        problems.append(Problem(zroot / layout.EVENTS_P, "polarity values other than +1/-1"))
    frame_t = steps.column("t_us").to_numpy()
    for row in episodes.to_pylist():
        problems += _check_episode(p, row, steps, keysteps, frame_t, offsets, t)
    problems += _check_sidecars(shard, episodes, meta)
    problems += _check_stage_arrays(shard, meta, F, K)
    return problems, episodes


def _check_episode(p: Path, row: dict, steps, keysteps, frame_t, offsets, t) -> list[Problem]:
    eid, f0, nf, k0, nk, e0 = (row[k] for k in ("episode", "frame_start", "num_frames", "keystep_start", "num_keysteps", "event_start"))
    out = []
    sp, kp = p / layout.STEPS_PARQUET, p / layout.KEYSTEPS_PARQUET
    ft = frame_t[f0:f0 + nf]
    if steps.column("episode").to_numpy()[f0:f0 + nf].tolist() != [eid] * nf or \
            steps.column("frame").to_numpy()[f0:f0 + nf].tolist() != list(range(nf)):
        out.append(Problem(sp, f"episode {eid}: rows {f0}..{f0 + nf - 1} are not its frames 0..{nf - 1}"))
    if np.any(np.diff(ft) <= 0):
        out.append(Problem(sp, f"episode {eid}: t_us not strictly increasing"))
    if offsets[f0] != e0 or offsets[f0 + nf] - e0 != row["num_events"]:
        out.append(Problem(p / layout.ARRAYS_ZARR / layout.FRAME_EVENT_OFFSETS,
                           f"episode {eid}: offsets give events {offsets[f0]}..{offsets[f0 + nf]}, episodes.parquet says {e0}+{row['num_events']}"))
        return out
    et = t[offsets[f0]:offsets[f0 + nf]]
    if np.any(np.diff(et) < 0):
        out.append(Problem(p / layout.ARRAYS_ZARR / layout.EVENTS_T, f"episode {eid}: event timestamps not monotonic"))
    if len(et):
        first = np.searchsorted(et, ft, side="left") + e0
        if not np.array_equal(first, offsets[f0:f0 + nf]):
            bad = int(np.nonzero(first != offsets[f0:f0 + nf])[0][0])
            out.append(Problem(p / layout.ARRAYS_ZARR / layout.FRAME_EVENT_OFFSETS,
                               f"episode {eid}: frame {bad} offset {offsets[f0 + bad]} does not match the event times (expected {first[bad]})"))
    ks = keysteps.slice(k0, nk)
    kf = ks.column("frame").to_numpy()
    if ks.column("episode").to_pylist() != [eid] * nk or ks.column("keystep").to_pylist() != list(range(nk)):
        out.append(Problem(kp, f"episode {eid}: keystep rows {k0}..{k0 + nk - 1} are not its keysteps 0..{nk - 1}"))
    if nk == 0 or kf[0] != 0 or np.any(np.diff(kf) <= 0) or kf[-1] >= nf:
        out.append(Problem(kp, f"episode {eid}: keystep frames must start at 0 and increase strictly below {nf}"))
    elif not np.array_equal(ks.column("t_us").to_numpy(), ft[kf]):
        out.append(Problem(kp, f"episode {eid}: keystep t_us differ from their frames' t_us"))
    return out


def _check_sidecars(shard: Shard, episodes, meta: dict) -> list[Problem]:
    """triggers.parquet / imu.parquet, where a shard has them: schema, episodes of this shard, times inside each
    episode and sorted, trigger polarity +-1."""
    out = []
    durations = {r["episode"]: r["duration_us"] for r in episodes.to_pylist()}
    for name, schema in ((layout.TRIGGERS_PARQUET, TRIGGERS_SCHEMA), (layout.IMU_PARQUET, IMU_SCHEMA)):
        path = shard.path / name
        if not path.is_file():
            continue
        table = _read_table(path, schema, out)
        if table is None:
            continue
        ids = table.column("episode_id").to_numpy()
        t = table.column("t_us").to_numpy()
        stray = sorted(set(ids.tolist()) - set(durations))
        if stray:
            out.append(Problem(path, f"rows of episodes {stray} that are not in this shard"))
            continue
        for eid in np.unique(ids):
            te = t[ids == eid]
            if np.any(np.diff(te) < 0) or te.min() < 0 or te.max() >= durations[eid]:
                out.append(Problem(path, f"episode {eid}: t_us must be sorted and inside [0, {durations[eid]})"))
        if schema is TRIGGERS_SCHEMA and len(t):
            pol = table.column("polarity").to_numpy()
            if not np.all((pol == 1) | (pol == -1)):
                out.append(Problem(path, "polarity values other than +1/-1"))
    return out


def _check_stage_arrays(shard: Shard, meta: dict, num_frames: int, num_keysteps: int) -> list[Problem]:
    out = []
    for stage, record in meta["stages"].items():
        for name, rows in record["arrays"].items():
            path = shard.path / layout.ARRAYS_ZARR / name
            if not shard.has_array(name):
                out.append(Problem(path, f"missing: stage '{stage}' has not finished this shard (rerun it)"))
                continue
            arr = shard.array(name)
            expected = num_keysteps if rows == "keysteps" else num_frames
            if arr.shape[0] != expected:
                out.append(Problem(path, f"{arr.shape[0]} rows, expected one per {rows[:-1]} ({expected})"))
            if arr.attrs.get(STAGE_ATTR) != stage or arr.attrs.get(HASH_ATTR) != record["params_hash"]:
                out.append(Problem(path, f"written with other '{stage}' parameters than dataset.json records (rerun with --overwrite)"))
    return out
