"""Output files outside a dataset are written as `.<name>.tmp-<host>-<pid>` (the dataset writers' rule) and renamed;
the next write into a folder sweeps the temps that killed writers left there."""
from __future__ import annotations

import os
import socket

from typer.testing import CliRunner

from cli.data import app
from echo_data.outputs import output_temp
from echo_data.store.synthetic import synthetic_dataset
from tests.processes import dead_pid


def test_the_temp_name_carries_host_and_pid(tmp_path):
    assert output_temp(tmp_path / "ep.mp4") == tmp_path / f".ep.mp4.tmp-{socket.gethostname()}-{os.getpid()}"


def test_view_and_export_mcap_sweep_what_killed_writers_left(tmp_path):
    source = synthetic_dataset(tmp_path / "ds", num_episodes=1, seed=3, num_frames=8, height=32, width=32,
                               num_keysteps=3)
    out = tmp_path / "out"
    out.mkdir()
    host, pid = socket.gethostname(), dead_pid()
    dead = [out / f".sheet.png.tmp-{host}-{pid}", out / f".old.mcap.tmp-{host}-{pid}", out / f".ep.mp4.tmp-{host}-{pid}"]
    kept = [out / f".other.png.tmp-{host}-{os.getpid()}",  # a live writer's
            out / f".remote.png.tmp-elsewhere-{pid}", out / ".hidden.png"]  # another host's (cannot be checked); not a temp
    for p in dead + kept:
        p.write_bytes(b"half")
    runner = CliRunner()
    result = runner.invoke(app, ["view", str(source), "--out", str(out / "sheet.png")])
    assert result.exit_code == 0, result.output
    assert [p for p in dead if p.exists()] == [] and all(p.exists() for p in kept)
    dead_mcap = out / f".ep0.mcap.tmp-{host}-{pid}"
    dead_mcap.write_bytes(b"half")
    result = runner.invoke(app, ["export-mcap", str(source), "--episode", "0", "--out", str(out / "ep0.mcap")])
    assert result.exit_code == 0, result.output
    assert not dead_mcap.exists() and (out / "ep0.mcap").stat().st_size > 0
    assert sorted(p.name for p in out.iterdir()) == sorted(["sheet.png", "ep0.mcap"] + [p.name for p in kept])
