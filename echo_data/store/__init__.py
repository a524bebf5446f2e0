"""Dataset format v1: writer, reader, stage records and validation. Readers of the format need only zarr + pyarrow."""
from echo_data.store.episode import Episode, EventArrays
from echo_data.store.errors import DatasetError, StageConflict
from echo_data.store.reader import Dataset, EpisodeReader, Shard
from echo_data.store.writer import DatasetWriter

__all__ = ["Dataset", "DatasetError", "DatasetWriter", "Episode", "EpisodeReader", "EventArrays", "Shard", "StageConflict"]
