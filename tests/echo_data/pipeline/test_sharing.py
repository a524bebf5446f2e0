"""Runs that share a dataset: the parts of a `--num-shards K --shard-index i` split give the bytes of one run; runs
started at once on the same work share it through claims; a killed run leaves no claim and no temp."""
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.pipeline.sharing import Split, Tally, claimed
from echo_data.pipeline.teacher_stage import FEATURES_ARRAY, PCA_FILE, cache_teacher
from echo_data.pipeline.voxelize_stage import voxelize_dataset
from echo_data.store import Dataset, DatasetWriter
from echo_data.store.claims import claim
from echo_data.store.synthetic import synthetic_config, synthetic_dataset
from echo_data.store.validate import validate_dataset
from echo_data.teacher import TeacherConfig
from echo_data.teacher.random_model import save_random_dinov3
from tests.processes import dead_pid

SHARDS = 5


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("sharing") / "ds", num_episodes=SHARDS, seed=2, num_frames=12,
                             height=32, width=32, num_keysteps=3)


@pytest.fixture
def dataset(source, tmp_path):
    return Path(shutil.copytree(source, tmp_path / "ds"))


def stored(root: Path, array: str) -> list[bytes]:
    return [b"".join(f.read_bytes() for f in sorted((s.path / "arrays.zarr" / array).rglob("c/**/*")) if f.is_file())
            for s in Dataset(root).shards]


def voxelize_processes(root: Path, *extra: list[str]) -> list[str]:
    """Start one `echo-data voxelize` process per argument list at once; their one-line summaries."""
    code = "import sys; from cli.data import app; sys.argv = ['echo-data', *sys.argv[1:]]; app()"
    procs = [subprocess.Popen([sys.executable, "-c", code, "voxelize", str(root), *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for args in extra]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0] * len(procs), [err[-500:] for _, err in outs]
    return [out.strip() for out, _ in outs]


def test_a_split_over_two_machines_gives_the_bytes_of_one_run(dataset, tmp_path):
    """The parts of a SLURM array, one after the other through the CLI (runs at once are the next test's)."""
    one = Path(shutil.copytree(dataset, tmp_path / "one"))
    voxelize_dataset(one, progress=False)
    summaries = []
    for part in ("0", "1"):
        result = CliRunner().invoke(app, ["voxelize", str(dataset), "--num-shards", "2", "--shard-index", part])
        assert result.exit_code == 0, result.output
        summaries.append(result.stdout.strip().splitlines()[-1])
    assert summaries[0].startswith("voxelized 2 shards (part 0 of 2) (0 already done)")
    assert summaries[1].startswith("voxelized 3 shards (part 1 of 2) (0 already done)")
    assert stored(dataset, "voxels") == stored(one, "voxels")
    assert validate_dataset(dataset) == []


def test_two_runs_at_once_share_the_shards_and_each_says_what_it_stored(dataset):
    summaries = voxelize_processes(dataset, [], [])
    written = [int(re.match(r"voxelized (\d+) shards", s)[1]) for s in summaries]
    assert sum(written) == SHARDS  # each shard written once, by one of them
    assert validate_dataset(dataset) == []
    assert not list((dataset / "shards").glob(".*"))  # no claim or temp left


def test_claims_pass_held_shards_over_and_come_back_for_them(tmp_path):
    DatasetWriter(tmp_path, {"x": 1}, (8, 8), (8, 8))
    done: set[str] = set()
    names = [f"shard-{i:05d}" for i in range(4)]
    tally = Tally()
    order = []
    with claim(tmp_path, names[1], "toy") as mine:  # another run is on shard 1, and finishes it
        assert mine
        with claim(tmp_path, names[1], "toy") as again:
            assert not again  # a claim is exclusive, also within one process
        work = claimed(tmp_path, "toy", names, lambda n: n, lambda n: n in done, tally)
        for name in work:
            order.append(name)
            done.add(name)
            if name == names[3]:
                done.add(names[1])
                break
    assert order == [names[0], names[2], names[3]]  # shard 1 was passed over
    assert list(work) == [] and tally.done_elsewhere == 1  # and found finished by its holder when it came back

    tally, order, done = Tally(), [], {names[0]}
    release = threading.Event()

    def holder():  # a run that holds shard 2 and dies without finishing it
        with claim(tmp_path, names[2], "toy"):
            release.wait()

    thread = threading.Thread(target=holder)
    thread.start()
    time.sleep(0.05)
    for name in claimed(tmp_path, "toy", names, lambda n: n, lambda n: n in done, tally):
        order.append(name)
        done.add(name)
        if name == names[3]:
            release.set()
    thread.join()
    assert order == [names[1], names[3], names[2]] and tally.done_before == 1


def test_a_killed_holder_leaves_no_claim(tmp_path):
    DatasetWriter(tmp_path, {"x": 1}, (8, 8), (8, 8))
    code = ("import sys, time; from echo_data.store.claims import claim\n"
            "with claim(sys.argv[1], 'shard-00000', 'toy') as mine:\n    print(mine, flush=True); time.sleep(60)")
    child = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "True"
    with claim(tmp_path, "shard-00000", "toy") as mine:
        assert not mine
    child.send_signal(signal.SIGKILL)
    child.wait()
    with claim(tmp_path, "shard-00000", "toy") as mine:
        assert mine


def test_every_temp_name_of_a_dead_writer_is_swept_on_the_next_run(dataset):
    """Temps named for a process that no longer exists, at every place the writers put one (and in the older
    `.tmp-<name>` form); a live process's temp is kept."""
    import socket

    host = socket.gethostname()
    pid = dead_pid()
    shard = dataset / "shards" / "shard-00001"
    files = [dataset / f".dataset.json.tmp-{host}-{pid}", dataset / f".episodes.parquet.tmp-{host}-{pid}",
             dataset / "teacher" / f".pca.npz.tmp-{host}-{pid}", dataset / "imports" / f".input-0000.json.tmp-{host}-{pid}"]
    folders = [dataset / "shards" / f".shard-00009.tmp-{host}-{pid}", dataset / "shards" / f".tmp-shard-00008-{host}-{pid}",
               shard / "arrays.zarr" / f".voxels.tmp-{host}-{pid}", shard / "arrays.zarr" / f".tmp-voxels-{host}-{pid}",
               shard / "arrays.zarr" / f".voxels-old.tmp-{host}-{pid}"]
    alive = dataset / "shards" / f".shard-00007.tmp-{host}-{__import__('os').getpid()}"
    for f in files:
        f.parent.mkdir(exist_ok=True)
        f.write_text("half")
    for d in folders + [alive]:
        (d / "c").mkdir(parents=True)
    DatasetWriter(dataset, synthetic_config(2, 12, 32, 32, 3), (32, 32), (32, 32))  # generate / import open one
    assert [p for p in files + folders if p.exists()] == [p for p in folders if "arrays.zarr" in str(p)]
    voxelize_dataset(dataset, progress=False)  # a stage sweeps the shards it writes
    assert [p for p in files + folders if p.exists()] == [] and alive.is_dir()
    assert validate_dataset(dataset) == []


def test_cache_teacher_split_over_two_runs_at_once_fits_one_basis(source, tmp_path, one_torch_thread):
    weights = save_random_dinov3(tmp_path / "dinov3")
    config = TeacherConfig(layers=(1, 2, 3, 4))
    one = Path(shutil.copytree(source, tmp_path / "one"))
    cache_teacher(one, weights, config, progress=False)
    split = Path(shutil.copytree(source, tmp_path / "split"))
    summaries = [None, None]

    def part(i):
        summaries[i] = cache_teacher(split, weights, config, progress=False, split=Split(2, i))

    threads = [threading.Thread(target=part, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(s.shards_written for s in summaries) == [2, 3]
    assert sorted(s.pca.split(" ")[0] for s in summaries) == ["fitted", "reused"]  # the second waited for the first
    assert (split / PCA_FILE).read_bytes() == (one / PCA_FILE).read_bytes()
    got, want = stored(split, FEATURES_ARRAY), stored(one, FEATURES_ARRAY)
    assert got == want and len(got) == SHARDS and np.frombuffer(got[0][:64], np.float16).any()
    assert validate_dataset(split) == []
