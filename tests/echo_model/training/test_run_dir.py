"""Portable runs: datasets recorded by fingerprint and relative path, found again after a move."""
from __future__ import annotations

import json
import shutil

import pytest

from echo_data.store import DatasetError
from echo_data.store.synthetic import synthetic_dataset
from echo_model.training.run_dir import dataset_fingerprint, dataset_refs, resolve_datasets


@pytest.fixture()
def tree(tmp_path):
    a = synthetic_dataset(tmp_path / "data" / "a", num_episodes=2, seed=1, num_frames=8, height=16, width=16,
                          num_keysteps=3)
    b = synthetic_dataset(tmp_path / "data" / "b", num_episodes=2, seed=2, num_frames=8, height=16, width=16,
                          num_keysteps=3)
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    record = {"datasets": dataset_refs([a, b], run)}
    (run / "run.json").write_text(json.dumps(record))
    return tmp_path, a, b, run, record


def test_fingerprints_follow_content_not_place(tree):
    tmp, a, b, run, record = tree
    assert record["datasets"][0]["path"] == "../../data/a"
    assert dataset_fingerprint(a) != dataset_fingerprint(b)
    shutil.copytree(a, tmp / "copy")
    assert dataset_fingerprint(tmp / "copy") == dataset_fingerprint(a)


def test_a_moved_tree_and_moved_datasets_are_found(tree):
    tmp, a, b, run, record = tree
    assert resolve_datasets(run, record) == [run / "../../data/a", run / "../../data/b"]
    shutil.move(tmp / "data", tmp / "elsewhere")
    with pytest.raises(DatasetError, match="--data"):
        resolve_datasets(run, record)
    found = resolve_datasets(run, record, [tmp / "elsewhere" / "b", tmp / "elsewhere" / "a"])
    assert found == [tmp / "elsewhere" / "a", tmp / "elsewhere" / "b"]  # in the run's order, matched by content
    with pytest.raises(DatasetError, match="../../data/b"):
        resolve_datasets(run, record, [tmp / "elsewhere" / "a"])
    (tmp / "moved").mkdir()
    shutil.move(tmp / "elsewhere", tmp / "moved" / "data")
    shutil.move(tmp / "runs", tmp / "moved" / "runs")  # run and data moved together: the relative paths hold
    assert [p.resolve() for p in resolve_datasets(tmp / "moved" / "runs" / "r", record)] == \
        [(tmp / "moved" / "data" / n).resolve() for n in "ab"]


def test_other_data_at_the_recorded_place_is_refused(tree):
    tmp, a, b, run, record = tree
    shutil.rmtree(a)
    synthetic_dataset(a, num_episodes=3, seed=1, num_frames=8, height=16, width=16, num_keysteps=3)
    with pytest.raises(DatasetError, match="fingerprints differ"):
        resolve_datasets(run, record)
