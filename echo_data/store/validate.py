"""`echo-data validate`: every check of format v1, reported as one problem per line with the file it concerns.

Two depths. quick: dataset.json, each shard.json, every array's dtype and shape against the format (stage arrays
against what their stage recorded), every chunk file present with its exact size and every table with the size
shard.json records; no data is read, so it costs a few file stats per chunk (stages run it on each shard before
using it). full (the default): the quick checks, then every byte: each chunk's CRC-32C, each table's, and the
content rules (event order and ranges, frame offsets, keystep rows, the episodes index).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import google_crc32c
import numpy as np
import pyarrow.parquet as pq
from tqdm import tqdm

from echo_data.store import layout
from echo_data.store.arrays import chunk_fix, chunk_problems
from echo_data.store.errors import DatasetError
from echo_data.store.metadata import has_rgb, read_dataset_json
from echo_data.store.reader import Shard
from echo_data.store.stages import HASH_ATTR, STAGE_ATTR
from echo_data.store.tables import EPISODES_SCHEMA, IMU_SCHEMA, KEYSTEPS_SCHEMA, STEPS_SCHEMA, TRIGGERS_SCHEMA

SHARD_FIX = "delete the shard directory and rerun the command that wrote it"


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def validate_dataset(root: Path | str, quick: bool = False, progress: bool = False) -> list[Problem]:
    """All problems found in the dataset at root (empty when it is valid); quick: sizes and types only."""
    root = Path(root)
    try:
        meta = read_dataset_json(root)
    except DatasetError as exc:
        return [Problem(exc.path, exc.message + (f" ({exc.fix})" if exc.fix else ""))]
    problems = [Problem(p, f"is not a shard (shards are folders named shard-NNNNN; move it out of "
                           f"{layout.shards_dir(root)})") for p in layout.stray_entries(root)]
    seen: dict[int, str] = {}
    tables = []
    all_readable = True
    for path in tqdm(layout.shard_dirs(root), desc="validate", unit="shard", disable=not progress):
        shard = Shard(path)
        if quick:
            problems += quick_problems(shard, meta)
            continue
        shard_problems, episodes = _check_shard(shard, meta)
        problems += shard_problems
        all_readable &= episodes is not None
        if episodes is not None:
            tables.append(episodes)
            for eid, name in zip(episodes.column("episode").to_pylist(), episodes.column("shard").to_pylist()):
                if eid in seen:
                    problems.append(Problem(path, f"episode {eid} is also stored in {seen[eid]}"))
                seen[eid] = path.name
                if name != path.name:
                    problems.append(Problem(path, f"episode {eid} names {name} as its shard (a copied or renamed "
                                                  f"shard folder: move it out of {layout.shards_dir(root)})"))
    if all_readable and not quick:  # the index can only be compared with shards that could be read
        problems += _check_episodes_table(root, tables)
    return problems


def arrays_without_checksums(root: Path | str) -> list[Path]:
    """The raw arrays whose chunks carry no CRC-32C (written before the format had them): validate can check only
    their sizes."""
    out = []
    for path in layout.shard_dirs(Path(root)):
        shard = Shard(path)
        for name in shard.array_names():
            arr, problem = _open_array(shard, name)
            if problem is None and arr.raw and not arr.checksummed:
                out.append(path / layout.ARRAYS_ZARR / name)
    return out


def check_shard_quick(shard: Shard, meta: dict, stage_arrays: bool = False) -> None:
    """Raise DatasetError for the first problem the quick check finds in the shard's own arrays and tables (and its
    stage arrays, with stage_arrays): what a stage runs before it reads a shard."""
    problems = quick_problems(shard, meta, stage_arrays)
    if problems:
        first = problems[0]
        more = (f"; {len(problems) - 1} more problem(s) in {shard.path} (`echo-data validate` lists them)"
                if len(problems) > 1 else "")
        raise DatasetError(first.path, first.message + more)


def _shard_counts(shard: Shard) -> tuple[dict | None, list[Problem]]:
    try:
        return shard.meta, []
    except DatasetError as exc:
        return None, [Problem(exc.path, f"{exc.message} ({exc.fix})")]


def base_arrays(meta: dict, num_frames: int, num_events: int) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """name -> (dtype, shape) of the arrays every shard holds (rgb only where the dataset has RGB frames)."""
    height, width = meta["rgb_size"]
    rgb = {layout.RGB: (np.dtype(np.uint8), (num_frames, height, width, 3))} if has_rgb(meta) else {}
    return {
        **rgb,
        layout.EVENTS_T: (np.dtype(np.int64), (num_events,)),
        layout.EVENTS_X: (np.dtype(np.uint16), (num_events,)),
        layout.EVENTS_Y: (np.dtype(np.uint16), (num_events,)),
        layout.EVENTS_P: (np.dtype(np.int8), (num_events,)),
        layout.FRAME_EVENT_OFFSETS: (np.dtype(np.int64), (num_frames + 1,)),
    }


def quick_problems(shard: Shard, meta: dict, stage_arrays: bool = True) -> list[Problem]:
    """The quick check of one shard: shard.json, table sizes, array types and shapes, chunk file sizes."""
    counts, problems = _shard_counts(shard)
    if counts is None:
        return problems
    if counts.get("config_hash") != meta["config_hash"]:
        problems.append(Problem(shard.path / layout.SHARD_JSON, f"written with another creation config than "
                                                                f"dataset.json records ({SHARD_FIX})"))
    problems += _table_problems(shard, counts, full=False)
    try:
        frames, keysteps, events = (int(counts[k]) for k in ("num_frames", "num_keysteps", "num_events"))
    except (KeyError, TypeError, ValueError):
        return problems + [Problem(shard.path / layout.SHARD_JSON, f"lacks its frame, keystep and event counts ({SHARD_FIX})")]
    for name, (dtype, shape) in base_arrays(meta, frames, events).items():
        problems += _array_problems(shard, name, dtype, shape, full=False)
    if stage_arrays:
        problems += _stage_array_problems(shard, meta, frames, keysteps, full=False)
    return problems


def _table_problems(shard: Shard, counts: dict, full: bool) -> list[Problem]:
    """Each table file against the size (and with full, the CRC-32C) shard.json records for it."""
    out = []
    for name, want in counts.get("files", {}).items():
        path = shard.path / name
        if not path.is_file():
            out.append(Problem(path, f"missing ({SHARD_FIX})"))
            continue
        size = path.stat().st_size
        if size != want["bytes"]:
            out.append(Problem(path, f"{size} bytes, shard.json records {want['bytes']} (truncated or overwritten; "
                                     f"{SHARD_FIX})"))
        elif full and google_crc32c.value(path.read_bytes()) != want["crc32c"]:
            out.append(Problem(path, f"bytes do not match the CRC-32C shard.json records (corrupt; {SHARD_FIX})"))
    return out


def _open_array(shard: Shard, name: str):
    """(the array, None) or (None, the problem that keeps it from being opened)."""
    path = shard.path / layout.ARRAYS_ZARR / name
    if not shard.has_array(name):
        return None, Problem(path, f"array missing ({SHARD_FIX})")
    try:
        return shard.array(name), None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return None, Problem(path / "zarr.json", f"unreadable array metadata ({type(exc).__name__}: {exc}; {SHARD_FIX})")


def _array_problems(shard: Shard, name: str, dtype: np.dtype | None, shape: tuple, full: bool) -> list[Problem]:
    """One array against its dtype and shape (None entries: any), then its chunk files."""
    path = shard.path / layout.ARRAYS_ZARR / name
    arr, problem = _open_array(shard, name)
    if problem is not None:
        return [problem]
    fits = len(arr.shape) == len(shape) and all(w is None or w == g for w, g in zip(shape, arr.shape))
    if (dtype is not None and arr.dtype != dtype) or not fits:
        want = ", ".join("*" if w is None else str(w) for w in shape) + ("," if len(shape) == 1 else "")
        return [Problem(path, f"{arr.dtype} {arr.shape}, expected {dtype if dtype is not None else 'any dtype'} "
                              f"({want}) ({chunk_fix(path, arr.attrs)})")]
    if not arr.raw:  # re-encoded (compressed) chunks: zarr reads them and checks what its codecs can
        if not full:
            return []
        try:
            arr.read()
        except Exception as exc:  # noqa: BLE001 - any decoding failure is a problem of this array
            return [Problem(path, f"unreadable through zarr ({type(exc).__name__}: {exc})")]
        return []
    return [Problem(Path(file), f"{what} ({chunk_fix(path, arr.attrs)})") for file, what in chunk_problems(arr, full)]


def _stage_array_problems(shard: Shard, meta: dict, num_frames: int, num_keysteps: int, full: bool) -> list[Problem]:
    out = []
    for stage, record in meta["stages"].items():
        types = record.get("array_types", {})
        for name, rows in record["arrays"].items():
            path = shard.path / layout.ARRAYS_ZARR / name
            if not shard.has_array(name):
                out.append(Problem(path, f"missing: stage '{stage}' has not finished this shard (rerun it)"))
                continue
            arr, problem = _open_array(shard, name)
            if problem is not None:
                out.append(problem)
                continue
            expected = num_keysteps if rows == "keysteps" else num_frames
            if arr.shape[0] != expected:
                out.append(Problem(path, f"{arr.shape[0]} rows, expected one per {rows[:-1]} ({expected})"))
                continue
            if arr.attrs.get(STAGE_ATTR) != stage or arr.attrs.get(HASH_ATTR) != record["params_hash"]:
                out.append(Problem(path, f"written with other '{stage}' parameters than dataset.json records "
                                         "(rerun with --overwrite)"))
                continue
            spec = types.get(name, {})
            dtype = np.dtype(spec["dtype"]) if "dtype" in spec else None
            shape = (expected, *spec["row_shape"]) if "row_shape" in spec else (expected,) + (None,) * (len(arr.shape) - 1)
            out += _array_problems(shard, name, dtype, shape, full)
    return out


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
    """Full check of one shard: (problems, its episodes table or None when a table cannot be read)."""
    p = shard.path
    counts, problems = _shard_counts(shard)
    if counts is not None:
        if counts.get("config_hash") != meta["config_hash"]:
            problems.append(Problem(p / layout.SHARD_JSON, "written with another creation config than dataset.json records"))
        problems += _table_problems(shard, counts, full=True)
    if problems:
        return problems, None
    steps = _read_table(p / layout.STEPS_PARQUET, STEPS_SCHEMA, problems)
    keysteps = _read_table(p / layout.KEYSTEPS_PARQUET, KEYSTEPS_SCHEMA, problems)
    episodes = _read_table(p / layout.SHARD_EPISODES_PARQUET, EPISODES_SCHEMA, problems)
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
    F, K, n_events = steps.num_rows, keysteps.num_rows, int(counts["num_events"])
    for name, (dtype, shape) in base_arrays(meta, F, n_events).items():
        problems += _array_problems(shard, name, dtype, shape, full=True)
    if problems:  # the content checks below would read damaged chunks
        return problems, episodes
    a = {n: shard.array(n) for n in names}
    He, We = meta["event_size"]
    offsets = a[layout.FRAME_EVENT_OFFSETS].read()
    off_path = zroot / layout.FRAME_EVENT_OFFSETS
    bad = _first_bad_offset(offsets, n_events)
    if bad is not None:
        problems.append(Problem(off_path, bad))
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
    problems += _stage_array_problems(shard, meta, F, K, full=True)
    return problems, episodes


def _first_bad_offset(offsets: np.ndarray, n_events: int) -> str | None:
    """What is wrong with frame_event_offsets (F+1,), naming the first bad index, or None."""
    if offsets[0] != 0:
        return f"offsets must start at 0, entry 0 is {offsets[0]}"
    down = np.flatnonzero(np.diff(offsets) < 0)
    if len(down):
        i = int(down[0]) + 1
        return f"offsets must not decrease: entry {i} is {offsets[i]}, below entry {i - 1} ({offsets[i - 1]})"
    if offsets[-1] != n_events:
        return f"the last entry ({len(offsets) - 1}) is {offsets[-1]}, expected the {n_events} events stored"
    return None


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

