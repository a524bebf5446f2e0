"""`echo-data generate --workers 2` when workers die (the out-of-memory killer's SIGKILL) and on Ctrl-C: an error
naming the episodes instead of a hang and nothing left that stops a rerun; Ctrl-C is one line, exit 130, no worker
and no temp left."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from echo_data.pipeline.generate_stage import GenerateConfig
from echo_data.store import Dataset, DatasetWriter
from echo_data.store.validate import validate_dataset

ARGS = ["generate", "--task", "fridge", "--episodes", "2", "--resolution", "32", "--workers", "2"]
CODE = "import sys; from cli.data import app; sys.argv = ['echo-data', *sys.argv[1:]]; app()"


def start(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CODE, *ARGS, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as from a terminal


def claim_holders(out: Path, timeout: float = 240) -> dict[int, int]:
    """episode -> pid of the worker recording it, once both workers hold their episode's claim (from /proc/locks)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        inodes = {}
        for e in range(2):
            try:
                inodes[os.stat(out / "shards" / f".shard-{e:05d}.write.lock").st_ino] = e
            except FileNotFoundError:
                pass
        holders = {}
        for line in Path("/proc/locks").read_text().splitlines():
            fields = line.split()
            if len(fields) > 5 and fields[1] == "FLOCK" and int(fields[5].split(":")[-1]) in inodes:
                holders[inodes[int(fields[5].split(":")[-1])]] = int(fields[4])
        if len(holders) == 2:
            return holders
        time.sleep(0.05)
    raise AssertionError("the workers never started recording")


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"


def test_killed_workers_end_generate_with_an_error_naming_their_episodes_and_leave_nothing_behind(tmp_path):
    """Both workers killed while they record: the run ends at once, and leaves nothing that stops a rerun."""
    out = tmp_path / "fridge"
    proc = start(out)
    holders = claim_holders(out)
    for pid in holders.values():
        os.kill(pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert proc.returncode == 1 and len(errors) == 1 and "Traceback" not in err
    first = errors[0].split(": ")[2]
    assert first in ("episode 0", "episode 1")
    assert errors[0].startswith(f"error: {out}: {first}: its worker process died before storing it (killed by "
                                "SIGKILL, as the out-of-memory killer does) (and 1 more episodes the same way); "
                                "generated 0 episodes")
    assert errors[0].endswith("rerun the same command to record the rest, with fewer --workers if memory ran out)")
    assert Dataset(out).episode_ids == [] and not list((out / "shards").glob(".*"))  # no claim or temp left
    config = GenerateConfig(task="fridge", episodes=2, resolution=32).dataset_config()
    writer = DatasetWriter(out, config, (32, 32), (32, 32))  # what a rerun opens
    assert writer.pending([0, 1]) == [0, 1] and validate_dataset(out) == []
    for episode in (0, 1):  # free for the rerun: recording them again is what generate's resume tests cover
        with writer.claim(episode) as mine:
            assert mine


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except FileNotFoundError:  # it ended meanwhile
        return b""


def workers_of(pid: int, timeout: float = 120) -> list[int]:
    """The worker processes of `pid` once two have started (the resource tracker aside)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        children = [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
                    for c in (task / "children").read_text().split()]
        found = [c for c in children if b"spawn_main" in cmdline(c)]
        if len(found) == 2:
            return found
        time.sleep(0.02)
    raise AssertionError("no workers started")


def test_ctrl_c_stops_the_workers_in_one_line(tmp_path):
    """Ctrl-C while the workers are still starting (importing, building their simulator)."""
    out = tmp_path / "fridge"
    proc = start(out)
    workers = workers_of(proc.pid)
    time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends to the whole process group
    _, err = proc.communicate(timeout=60)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert proc.returncode == 130 and "Traceback" not in err
    assert errors == ["error: interrupted (what was stored before is kept; rerun the same command to resume)"]
    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(pid) for pid in workers)
    assert not list((out / "shards").glob(".*")) and not list(out.glob(".*tmp*"))
