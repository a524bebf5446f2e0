"""Start-up of the command-line tools: wall time of each command as a fresh process, best of --repeats, beside the
bare interpreter (`python -c pass`) timed in the same run.

  --help of echo-data, echo-train, echo-eval and a subcommand each      target < 0.5 s
  echo-data import of the 0.9 MB rosbag2 evt3 fixture (event-only, --frame-rate 30), numba's cache warm
                                                                         target < 2 s
  echo-data import of the AEDAT 4.0 fixture (no compiled decoder: numba is not loaded)

The commands are run round-robin (one of each per round), so a burst of load from other jobs touches them alike.
Usage: python bench/startup.py [--repeats 7]
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
FIXTURES = ROOT / "tests" / "fixtures" / "recordings"
HELP_TARGET_S, IMPORT_TARGET_S = 0.5, 2.0


def commands(work: Path) -> dict[str, tuple[list[str], float | None]]:
    """name -> (argv, target seconds or None)."""
    data, train, evaluate = str(BIN / "echo-data"), str(BIN / "echo-train"), str(BIN / "echo-eval")
    return {
        "python -c pass": ([sys.executable, "-c", "pass"], None),
        "echo-data --help": ([data, "--help"], HELP_TARGET_S),
        "echo-data import --help": ([data, "import", "--help"], HELP_TARGET_S),
        "echo-train --help": ([train, "--help"], HELP_TARGET_S),
        "echo-train policy --help": ([train, "policy", "--help"], HELP_TARGET_S),
        "echo-eval --help": ([evaluate, "--help"], HELP_TARGET_S),
        "echo-eval run --help": ([evaluate, "run", "--help"], HELP_TARGET_S),
        "import evt3 bag (0.9 MB)": ([data, "import", str(FIXTURES / "evt3_trigger"), "--frame-rate", "30", "--out",
                                      str(work / "evt3")], IMPORT_TARGET_S),
        "import AEDAT4 (41 kB)": ([data, "import", str(FIXTURES / "davis_dv_processing.aedat4"), "--out",
                                   str(work / "aedat4")], None),
    }


def run_once(argv: list[str], work: Path) -> float:
    for out in ("evt3", "aedat4"):
        shutil.rmtree(work / out, ignore_errors=True)
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        table = commands(work)
        for argv, _ in table.values():  # once untimed: numba's cache and the OS file cache warm
            run_once(argv, work)
        best = {name: float("inf") for name in table}
        for _ in range(args.repeats):
            for name, (argv, _) in table.items():
                best[name] = min(best[name], run_once(argv, work))
    base = best["python -c pass"]
    failed = 0
    print(f"best of {args.repeats}, seconds wall (python -c pass = {base:.3f} s)")
    for name, (_, target) in table.items():
        verdict = ""
        if target is not None:
            ok = best[name] < target
            failed += not ok
            verdict = f"target < {target:g} s: {'PASS' if ok else 'FAIL'}"
        print(f"{name:<28}{best[name]:8.3f}{best[name] / base:9.1f}x pass   {verdict}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
