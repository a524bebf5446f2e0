"""Dataset format v1: writer, reader, stage records and validation. Readers of the format need only zarr + pyarrow.

The names below load on first use, so importing a light module of the package (errors, layout) does not import
zarr and pyarrow (a command's --help stays fast)."""
from importlib import import_module

_HOMES = {"Episode": "episode", "EventArrays": "episode", "DatasetError": "errors", "StageConflict": "errors",
          "Dataset": "reader", "EpisodeReader": "reader", "Shard": "reader", "DatasetWriter": "writer"}

__all__ = ["Dataset", "DatasetError", "DatasetWriter", "Episode", "EpisodeReader", "EventArrays", "Shard", "StageConflict"]


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(import_module(f"echo_data.store.{_HOMES[name]}"), name)
    raise AttributeError(f"module 'echo_data.store' has no attribute {name!r}")
