"""The episodes index: every shard's episodes.parquet gathered into one table, refusing copied or renamed shards."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from echo_data.store import layout
from echo_data.store.errors import DatasetError
from echo_data.store.tables import EPISODES_SCHEMA


def parquet_table(path: Path) -> pa.Table:
    """One parquet file as a table (through pq.ParquetFile, which does not import pyarrow.dataset as pq.read_table
    does: a tenth of a second of every command's start)."""
    with pq.ParquetFile(path) as f:
        return f.read()


def read_parquet(path: Path) -> pa.Table:
    """parquet_table with a DatasetError that names the file when it is missing or unreadable."""
    if not path.is_file():
        raise DatasetError(path, "missing", "the shard is incomplete: delete the shard directory and rerun the command that wrote it")
    try:
        return parquet_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise DatasetError(path, f"unreadable parquet ({exc})",
                           "the file is truncated or corrupt: delete its shard directory and rerun the command that wrote it")


def episodes_index(shards: list[tuple[Path, pa.Table]]) -> pa.Table:
    """(shard folder, its episodes.parquet) of every shard -> one row per episode, sorted by id. Raises DatasetError
    for a shard whose rows name another shard (a copied or renamed folder) and for an episode stored twice."""
    for path, table in shards:
        names = set(table.column("shard").to_pylist()) - {path.name}
        if names:
            raise DatasetError(path, f"holds the episodes of {', '.join(sorted(names))} (a copied or renamed shard "
                                     "folder)", f"move it out of {path.parent}")
    tables = [table for _, table in shards]
    table = (pa.concat_tables(tables) if tables else EPISODES_SCHEMA.empty_table()).sort_by("episode")
    ids = table.column("episode").to_numpy()
    twice = ids[1:][ids[1:] == ids[:-1]]
    if len(twice):
        import pyarrow.compute as pc  # only here: it costs ~0.2 s to import

        where = table.filter(pc.equal(table.column("episode"), int(twice[0]))).column("shard").to_pylist()
        raise DatasetError(shards[0][0].parent, f"episode {int(twice[0])} is stored in {' and '.join(where)}",
                           "move the extra copy out of shards/ and run `echo-data reindex`")
    return table


def check_placement(table: pa.Table, episodes_per_shard: int, shards_dir: Path) -> None:
    """Raise DatasetError for the first episode that lies in another shard than episode // episodes_per_shard."""
    episode, shard = table.column("episode").to_numpy(), table.column("shard").to_pylist()
    index = np.array([layout.shard_index(s) for s in shard], np.int64)
    bad = np.flatnonzero(index != episode // episodes_per_shard)
    if len(bad):
        e = int(episode[bad[0]])
        raise DatasetError(shards_dir / shard[bad[0]], f"holds episode {e}, which belongs in "
                           f"{layout.shard_name(e // episodes_per_shard)}", "move the shard back to that name")
