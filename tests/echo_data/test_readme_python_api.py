"""The README's `## Python API` blocks run as written against data/umbrella_ev-4, before and after the stages."""
from __future__ import annotations

import re
from pathlib import Path


from echo_data.pipeline.voxelize_stage import voxelize_dataset
from echo_data.store.synthetic import synthetic_dataset
from tests.dataset_factories import write_patch_teacher

README = Path(__file__).resolve().parents[2] / "README.md"


def python_api_blocks() -> list[str]:
    text = README.read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def run_blocks(capsys) -> str:
    namespace: dict = {}
    for block in python_api_blocks():
        exec(compile(block, str(README), "exec"), namespace)
    return capsys.readouterr().out


def test_the_section_has_the_blocks_a_user_needs():
    code = "\n".join(python_api_blocks())
    for name in ("open_dataset", ".episode(", ".rgb", ".t_us", ".events(", ".keysteps", ".steps", ".voxels()",
                 ".teacher()", "FrameSamples", "collate"):
        assert name in code, name


def test_blocks_run_against_a_fresh_dataset_and_after_the_stages(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    root = synthetic_dataset(Path("data/umbrella_ev-4"), num_episodes=2, seed=4, num_frames=24, height=32,
                             width=32, num_keysteps=4)
    out = run_blocks(capsys)
    assert "2 episodes, (32, 32) RGB" in out and "teacher features" not in out
    assert re.search(r"torch.Size\(\[8, 2, 32, 32, 3\]\) torch.Size\(\[8, 3, 7\]\) torch.Size\(\[8, 3\]\)", out)
    voxelize_dataset(root, progress=False)
    write_patch_teacher(root, grid=16)
    out = run_blocks(capsys)
    assert "teacher features (4, 256, 256)" in out
