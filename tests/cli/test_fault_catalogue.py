"""The catalogue of bad input and faults: each row damages a copy of a small dataset (or gives a bad path or flag),
runs one command, and checks its exit code, that it says one line naming the file and the fix, and that nothing
that was on disk before the command changed."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.pipeline.voxelize_stage import voxelize_dataset
from echo_data.store.synthetic import synthetic_dataset, synthetic_episode
from tests.echo_data.store.chunks import read_chunk, write_chunk_values

SHARD0 = "shards/shard-00000"
SHARD1 = "shards/shard-00001"
Z0 = f"{SHARD0}/arrays.zarr"
Z1 = f"{SHARD1}/arrays.zarr"
SHARD_FIX = "delete the shard directory and rerun the command that wrote it"
STAGE_FIX = "rerun the stage 'voxelize' that wrote it"


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """Two one-episode shards of 32x32 frames, voxelized."""
    root = synthetic_dataset(tmp_path_factory.mktemp("catalogue") / "ds", num_episodes=2, seed=4, num_frames=24,
                             height=32, width=32, num_keysteps=4)
    voxelize_dataset(root, progress=False)
    return root


# What a row does to the dataset copy `root` (tmp: a scratch folder beside it); each returns nothing.
def delete(rel):
    return lambda root, tmp: (root / rel).unlink()


def truncate(rel, keep=100):
    return lambda root, tmp: (root / rel).write_bytes((root / rel).read_bytes()[:keep])


def flip(rel, offset=37):
    def damage(root, tmp):
        data = bytearray((root / rel).read_bytes())
        data[offset] ^= 0x40
        (root / rel).write_bytes(bytes(data))
    return damage


def edit_json(rel, change: Callable[[dict], None]):
    def damage(root, tmp):
        meta = json.loads((root / rel).read_text())
        change(meta)
        (root / rel).write_text(json.dumps(meta))
    return damage


def write_text(rel, text):
    return lambda root, tmp: (root / rel).write_text(text)


def edit_chunk(rel, dtype, change: Callable[[np.ndarray], None]):
    """Change values and rewrite the chunk's CRC-32C to match (what a buggy writer would leave)."""
    def damage(root, tmp):
        values = read_chunk(root / rel, dtype)
        change(values)
        write_chunk_values(root / rel, values)
    return damage


def copy_dir(src, dst):
    return lambda root, tmp: shutil.copytree(root / src, root / dst)


def both(*damages):
    def damage(root, tmp):
        for d in damages:
            d(root, tmp)
    return damage


def nothing(root, tmp):
    pass


def recording_cut_in_first_chunk(root, tmp):
    from mcap.reader import make_reader

    from tests.echo_data.io.test_mcap import write_recording

    ep = synthetic_episode(0, seed=5, num_frames=12, height=32, width=48)
    (path,) = write_recording([tmp / "full.mcap"], ep, ep.events, chunk_size=16 << 10)
    with open(path, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0]
    (tmp / "cut.mcap").write_bytes(path.read_bytes()[: first.chunk_start_offset + 100])


def garbage_weights(root, tmp):
    from echo_data.teacher.random_model import save_random_dinov3

    save_random_dinov3(tmp / "weights")
    (tmp / "weights" / "model.safetensors").write_bytes(b"not a checkpoint" * 64)


def set_dtype(dtype):
    return lambda meta: meta.update(data_type=dtype)


def set_version(version):
    return lambda meta: meta.update(version=version)


def decrease_entry(values):
    values[5] = values[4] - 1


def outside_sensor(values):
    values[3] = 40


@dataclass(frozen=True)
class Case:
    name: str
    damage: Callable
    args: list[str]  # {root} and {tmp} are filled in
    code: int
    names: str  # the file (or flag) the line names, relative to root, or "{tmp}/..."
    says: str  # what the line says: the problem and its fix


CASES = [
    # chunks: missing, truncated, corrupt (a byte flipped) - found by validate, refused by the readers and stages
    Case("rgb chunk deleted: validate", delete(f"{Z0}/rgb/c/1/0/0/0"), ["validate", "{root}"], 1,
         f"{Z0}/rgb/c/1/0/0/0", f"chunk file missing ({SHARD_FIX})"),
    Case("rgb chunk deleted: view", delete(f"{Z0}/rgb/c/1/0/0/0"),
         ["view", "{root}", "--episode", "0", "--out", "{tmp}/sheet.png"], 1, f"{Z0}/rgb/c/1/0/0/0",
         f"chunk file missing ({SHARD_FIX}; `echo-data validate` lists every damaged chunk)"),
    Case("rgb chunk truncated: view", truncate(f"{Z1}/rgb/c/0/0/0/0"),
         ["view", "{root}", "--episode", "1", "--out", "{tmp}/sheet.png"], 1, f"{Z1}/rgb/c/0/0/0/0",
         "chunk file truncated or overwritten: 100 bytes, expected 49156"),
    Case("rgb chunk truncated: validate", truncate(f"{Z1}/rgb/c/0/0/0/0"), ["validate", "{root}"], 1,
         f"{Z1}/rgb/c/0/0/0/0", "chunk file truncated or overwritten: 100 bytes, expected 49156"),
    Case("rgb byte flipped: validate", flip(f"{Z0}/rgb/c/0/0/0/0"), ["validate", "{root}"], 1,
         f"{Z0}/rgb/c/0/0/0/0", f"chunk bytes do not match their CRC-32C checksum (corrupt) ({SHARD_FIX})"),
    Case("events/x byte flipped: validate", flip(f"{Z1}/events/x/c/0"), ["validate", "{root}"], 1,
         f"{Z1}/events/x/c/0", "do not match their CRC-32C checksum"),
    Case("events/t chunk deleted: voxelize refuses the shard", both(
        lambda root, tmp: shutil.rmtree(root / Z1 / "voxels"), delete(f"{Z1}/events/t/c/0")),
         ["voxelize", "{root}"], 1, f"{Z1}/events/t/c/0", f"chunk file missing ({SHARD_FIX}); the other shards were done: "
                                                         "voxelized 0 shards (1 already done)"),
    Case("events/t chunk truncated: validate --quick", truncate(f"{Z0}/events/t/c/0"),
         ["validate", "{root}", "--quick"], 1, f"{Z0}/events/t/c/0", "chunk file truncated or overwritten: 100 bytes"),
    Case("offsets chunk deleted: view", delete(f"{Z0}/frame_event_offsets/c/0"),
         ["view", "{root}", "--episode", "0", "--out", "{tmp}/sheet.png"], 1, f"{Z0}/frame_event_offsets/c/0",
         "chunk file missing"),
    Case("voxels byte flipped: validate names the stage to rerun", flip(f"{Z0}/voxels/c/0/0/0/0", 999),
         ["validate", "{root}"], 1, f"{Z0}/voxels/c/0/0/0/0", f"checksum (corrupt) (delete {{root}}/{Z0}/voxels "
                                                             f"and {STAGE_FIX})"),
    Case("voxels chunk truncated: view --voxels", truncate(f"{Z1}/voxels/c/0/0/0/0"),
         ["view", "{root}", "--episode", "1", "--voxels", "--out", "{tmp}/sheet.png"], 1, f"{Z1}/voxels/c/0/0/0/0",
         STAGE_FIX),
    # array metadata against the format and the stage records
    Case("stage array dtype edited", edit_json(f"{Z0}/voxels/zarr.json", set_dtype("int16")), ["validate", "{root}"],
         1, f"{Z0}/voxels", f"int16 (4, 6, 32, 32), expected int8 (4, 6, 32, 32) (delete {{root}}/{Z0}/voxels"),
    Case("event array dtype edited", edit_json(f"{Z1}/events/t/zarr.json", set_dtype("int32")),
         ["validate", "{root}", "--quick"], 1, f"{Z1}/events/t", f"int32 "),
    Case("stage array shape edited", edit_json(f"{Z1}/voxels/zarr.json", lambda m: (
        m.update(shape=[4, 3, 32, 64]), m["chunk_grid"]["configuration"].update(chunk_shape=[16, 3, 32, 64]))),
         ["validate", "{root}"], 1, f"{Z1}/voxels", "(4, 3, 32, 64), expected int8 (4, 6, 32, 32)"),
    Case("array metadata not JSON", write_text(f"{Z0}/events/p/zarr.json", "{ nope"), ["validate", "{root}"], 1,
         f"{Z0}/events/p/zarr.json", f"unreadable array metadata (JSONDecodeError"),
    Case("stage array missing from a shard", lambda root, tmp: shutil.rmtree(root / Z1 / "voxels"),
         ["validate", "{root}"], 1, f"{Z1}/voxels", "missing: stage 'voxelize' has not finished this shard (rerun it)"),
    # tables and json files
    Case("keysteps.parquet truncated", truncate(f"{SHARD0}/keysteps.parquet", 500), ["validate", "{root}", "--quick"],
         1, f"{SHARD0}/keysteps.parquet", "500 bytes, shard.json records"),
    Case("steps.parquet byte flipped", flip(f"{SHARD1}/steps.parquet", 700), ["validate", "{root}"], 1,
         f"{SHARD1}/steps.parquet", f"bytes do not match the CRC-32C shard.json records (corrupt; {SHARD_FIX})"),
    Case("steps.parquet truncated: view", truncate(f"{SHARD1}/steps.parquet", 500),
         ["view", "{root}", "--episode", "1", "--out", "{tmp}/sheet.png"], 1, f"{SHARD1}/steps.parquet",
         "unreadable parquet"),
    Case("shard.json deleted", delete(f"{SHARD1}/shard.json"), ["validate", "{root}"], 1, f"{SHARD1}/shard.json",
         f"missing ({SHARD_FIX})"),
    Case("dataset.json not JSON", write_text("dataset.json", "{"), ["info", "{root}"], 1, "dataset.json",
         "not valid JSON"),
    Case("dataset.json of another format version", edit_json("dataset.json", set_version(7)),
         ["voxelize", "{root}"], 1, "dataset.json", "format version 7, this toolkit reads version 1 (convert it"),
    Case("episodes.parquet deleted", delete("episodes.parquet"), ["validate", "{root}"], 1, "episodes.parquet",
         "missing (rebuild it with `echo-data reindex DIR`)"),
    # content a writer got wrong, with valid checksums
    Case("offsets decrease", edit_chunk(f"{Z0}/frame_event_offsets/c/0", np.int64, decrease_entry),
         ["validate", "{root}"], 1, f"{Z0}/frame_event_offsets", "offsets must not decrease: entry 5 is"),
    Case("events outside the sensor", edit_chunk(f"{Z1}/events/x/c/0", np.uint16, outside_sensor),
         ["validate", "{root}"], 1, f"{Z1}/events", "event coordinates outside the 32x32 sensor"),
    # shards/ holding what is not a shard
    Case("copied shard: reindex", copy_dir(SHARD1, "shards/shard-00007"), ["reindex", "{root}"], 1,
         "shards/shard-00007", "holds the episodes of shard-00001 (a copied or renamed shard folder) (move it out"),
    Case("copied shard: info does not count it twice", copy_dir(SHARD1, "shards/shard-00007"), ["info", "{root}"], 1,
         "shards/shard-00007", "a copied or renamed shard folder"),
    Case("stray file in shards/: reindex", write_text("shards/notes.txt", "x"), ["reindex", "{root}"], 1,
         "shards/notes.txt", "is not a shard (shards are folders named shard-NNNNN) (move it out of"),
    Case("stray shard-* folder: reindex", copy_dir(SHARD0, "shards/shard-00000.bak"), ["reindex", "{root}"], 1,
         "shards/shard-00000.bak", "is not a shard"),
    Case("stray shard-* folder: validate", copy_dir(SHARD0, "shards/shard-00000 copy"), ["validate", "{root}"], 1,
         "shards/shard-00000 copy", "is not a shard"),
    # input files of the other commands
    Case("MCAP cut inside its first chunk", recording_cut_in_first_chunk,
         ["import-mcap", "{tmp}/cut.mcap", "--out", "{tmp}/real"], 1, "{tmp}/cut.mcap",
         "truncated: the file ends after 170 bytes, inside its first chunk of"),
    Case("garbage safetensors weights", garbage_weights,
         ["cache-teacher", "{root}", "--weights", "{tmp}/weights", "--layers", "1,2,3,4"], 2, "--weights",
         "could not load the weights (Error while deserializing header"),
    # paths and flags
    Case("dataset path is a file", nothing, ["voxelize", "{root}/dataset.json"], 1, "dataset.json",
         "is a file, not a dataset directory (give the dataset's folder)"),
    Case("missing dataset folder", nothing, ["info", "{tmp}/nope"], 1, "{tmp}/nope", "no such dataset directory"),
    Case("--out names a file", nothing, ["generate", "--task", "laptop", "--out", "{root}/episodes.parquet"], 1,
         "episodes.parquet", "is a file, not a dataset directory (choose another --out)"),
    Case("--out below a file", nothing, ["generate", "--task", "laptop", "--out", "{root}/dataset.json/x"], 1,
         "dataset.json/x", "not a directory (a file stands where a folder is needed: choose another --out)"),
    Case("view --out in a missing folder", nothing, ["view", "{root}", "--out", "{tmp}/no/sheet.mp4"], 1,
         "{tmp}/no", "no such folder (create it first (mkdir -p {tmp}/no))"),
    Case("export-mcap --out in a missing folder", nothing,
         ["export-mcap", "{root}", "--episode", "0", "--out", "{tmp}/no/ep.mcap"], 1, "{tmp}/no", "no such folder"),
    Case("--ev out of range", nothing, ["generate", "--task", "laptop", "--ev", "-40", "--out", "{tmp}/g"], 2,
         "--ev", "10"),
    Case("--shard-index outside the split", nothing, ["voxelize", "{root}", "--num-shards", "2", "--shard-index", "2"],
         2, "--shard-index", "must be in [0, 1] for --num-shards 2"),
    Case("another run's parameters", nothing, ["voxelize", "{root}", "--bins", "3"], 1, "dataset.json",
         "'voxelize' was already run with other parameters (bins differ) (rerun with the same parameters to resume, "
         "or pass --overwrite"),
]


def snapshot(root: Path) -> dict[str, str]:
    """sha256 of every file under root (lock files aside)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not p.name.endswith(".lock")}


def run(args: list[str]):
    """(exit code, stdout lines, the `error:` lines and `Error:` lines); a traceback fails the test."""
    result = CliRunner().invoke(app, args)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith(("error:", "Error:"))]
    return result.exit_code, result.stdout.strip().splitlines(), errors


def expected_line(case: Case, root: Path, tmp: Path) -> tuple[str, str]:
    fill = lambda text: text.replace("{root}", str(root)).replace("{tmp}", str(tmp))  # noqa: E731
    names = fill(case.names)
    return (names if names.startswith(("/", "--")) else str(root / names)), fill(case.says)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault(case, source, tmp_path):
    root = Path(shutil.copytree(source, tmp_path / "ds"))
    tmp = tmp_path / "scratch"
    tmp.mkdir()
    case.damage(root, tmp)
    before = snapshot(root)
    code, stdout, errors = run([a.replace("{root}", str(root)).replace("{tmp}", str(tmp)) for a in case.args])
    names, says = expected_line(case, root, tmp)
    lines = stdout if case.args[0] == "validate" else errors  # validate prints one line per problem
    assert code == case.code
    assert len(lines) == 1, lines
    assert names in lines[0] and says in lines[0], lines[0]
    after = snapshot(root)
    assert {k: v for k, v in after.items() if k in before} == before  # nothing that was there changed


def test_catalogue_is_at_least_thirty_cases():
    assert len(CASES) >= 30 and len({c.name for c in CASES}) == len(CASES)


def test_quick_check_reads_no_data_and_so_misses_a_flipped_byte(source, tmp_path):
    """The two depths differ as documented: --quick only compares sizes."""
    root = Path(shutil.copytree(source, tmp_path / "ds"))
    flip(f"{Z0}/rgb/c/0/0/0/0")(root, tmp_path)
    assert run(["validate", str(root), "--quick"])[0] == 0
    assert run(["validate", str(root)])[0] == 1


def test_voxelize_refusing_a_damaged_shard_still_does_the_others(source, tmp_path):
    root = Path(shutil.copytree(source, tmp_path / "ds"))
    for shard in (SHARD0, SHARD1):
        shutil.rmtree(root / shard / "arrays.zarr" / "voxels")
    (root / Z1 / "events" / "t" / "c" / "0").unlink()
    code, _, errors = run(["voxelize", str(root)])
    assert code == 1 and "voxelized 1 shards" in errors[0]
    assert np.array_equal(read_chunk(root / Z0 / "voxels/c/0/0/0/0", np.int8),
                          read_chunk(source / Z0 / "voxels/c/0/0/0/0", np.int8))
    assert not (root / Z1 / "voxels").exists()


def read_only(path: Path):
    """Make `path` unwritable for this process: chmod for a user, the immutable flag for root (who ignores modes)."""
    if os.geteuid() != 0:
        path.chmod(0o555)
        return lambda: path.chmod(0o755)
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(path)]).returncode != 0:
        pytest.skip("no way to make a folder read-only for root here (chattr +i)")
    return lambda: subprocess.run(["chattr", "-i", str(path)], check=True)


def test_read_only_dataset_folder(source, tmp_path):
    root = Path(shutil.copytree(source, tmp_path / "ds"))
    shutil.rmtree(root / Z0 / "voxels")
    before = snapshot(root)
    undo = read_only(root)
    try:
        code, _, errors = run(["voxelize", str(root), "--overwrite", "--bins", "3"])
    finally:
        undo()
    assert code == 1 and len(errors) == 1
    assert errors[0].startswith(f"error: {root / 'dataset.json'}: ") and "choose another --out or fix the folder's " \
                                                                          "permissions" in errors[0]
    assert snapshot(root) == before


def test_full_disk_loses_nothing_and_a_rerun_completes(source, tmp_path):
    """A file size limit (the kernel's EFBIG, like ENOSPC on a full disk) hit while writing the volumes."""
    root = Path(shutil.copytree(source, tmp_path / "ds"))
    for shard in (SHARD0, SHARD1):
        shutil.rmtree(root / shard / "arrays.zarr" / "voxels")
    before = snapshot(root)
    limit = "import resource; resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000)); "
    code = limit + "import sys; from cli.data import app; sys.argv = ['echo-data', 'voxelize', sys.argv[1]]; app()"
    result = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True, text=True)
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert result.returncode == 1 and len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
    assert errors[0].startswith(f"error: {root / Z0 / 'voxels'}: file too large (a file size limit was hit")
    assert snapshot(root) == before and not [p for p in root.rglob(".*tmp-*")]
    code, _, _ = run(["voxelize", str(root)])
    assert code == 0 and run(["validate", str(root)])[0] == 0


def test_arrays_without_checksums_are_size_checked_and_the_ok_line_says_so(source, tmp_path):
    """A raw array as plain zarr writes it (no crc32c codec) still validates and reads, and validate says that only
    its sizes could be checked."""
    import zarr

    from echo_data.store import Dataset

    root = Path(shutil.copytree(source, tmp_path / "ds"))
    values = np.arange(1, 25, dtype=np.int16)
    zarr.open_group(str(root / Z0), mode="a").create_array("extra", shape=(24,), dtype="int16", chunks=(16,),
                                                           compressors=None, filters=None)[:] = values
    result = CliRunner().invoke(app, ["validate", str(root)])
    assert result.exit_code == 0
    assert result.stdout.strip() == (f"ok: {root} is a valid format v1 dataset (checksums verified, but 1 arrays have "
                                     f"none (e.g. {root / Z0 / 'extra'}): only their sizes)")
    assert np.array_equal(Dataset(root).shards[0].array("extra").read(), values)
    assert CliRunner().invoke(app, ["validate", str(source)]).stdout.strip().endswith("(every checksum verified)")
