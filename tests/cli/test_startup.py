"""What the command-line tools load before a command runs: cli/ only parses and prints, so `--help` stays fast; the
heavy libraries load inside the commands, and numba only for formats with a compiled decoder. (The times themselves
are measured by bench/startup.py.)"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "recordings"
HEAVY = ("torch", "numba", "pyarrow", "zarr", "numpy", "cv2", "robosuite", "mujoco", "transformers", "av", "rerun")

PROBE = """
import json, sys
from pathlib import Path
import typer
from typer.testing import CliRunner
import cli.data, cli.evaluate, cli.train
for app in (cli.data.app, cli.evaluate.app, cli.train.app):
    for command in [[]] + [[name] for name in typer.main.get_command(app).commands]:
        assert CliRunner().invoke(app, [*command, "--help"]).exit_code == 0, command
loaded = {"cli": [m for m in HEAVY if m in sys.modules]}
from echo_data.io.importer import import_recordings
import_recordings([Path(sys.argv[1])], Path(sys.argv[2]), progress=False)
loaded["aedat4 import"] = [m for m in ("numba", "torch") if m in sys.modules]
print(json.dumps(loaded))
"""


def test_every_help_loads_no_heavy_library_and_an_aedat4_import_no_numba(tmp_path):
    code = f"HEAVY = {HEAVY!r}\n{PROBE}"
    done = subprocess.run([sys.executable, "-c", code, str(FIXTURES / "davis_dv_processing.aedat4"), str(tmp_path / "ds")],
                          capture_output=True, text=True, check=True)
    assert json.loads(done.stdout.splitlines()[-1]) == {"cli": [], "aedat4 import": []}
