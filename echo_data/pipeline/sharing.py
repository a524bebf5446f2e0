"""How runs of a stage share one dataset: a fixed split of the shards over machines (`--num-shards K
--shard-index i`, for a SLURM array or a Ray job), and claims, so that runs started at once on overlapping work
(two terminals, a restarted job beside a slow one) each take shards the other is not working on."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, TypeVar

from echo_data.store import Dataset, Shard
from echo_data.store.claims import claim
from echo_data.store.errors import DatasetError
from echo_data.store.stages import shard_has_stage
from echo_data.store.validate import check_shard_quick

T = TypeVar("T")


@dataclass(frozen=True)
class Split:
    """Machine `shard_index` of `num_shards` takes the contiguous part `part(items)` of the work."""

    num_shards: int = 1
    shard_index: int = 0

    def __post_init__(self) -> None:
        if self.num_shards < 1:
            raise ValueError(f"--num-shards must be at least 1, got {self.num_shards}")
        if not 0 <= self.shard_index < self.num_shards:
            raise ValueError(f"--shard-index must be in [0, {self.num_shards - 1}] for --num-shards "
                             f"{self.num_shards}, got {self.shard_index}")

    def bounds(self, n: int) -> tuple[int, int]:
        """[lo, hi) of this machine's part of n items; the parts of all machines cover 0..n-1 once."""
        return self.shard_index * n // self.num_shards, (self.shard_index + 1) * n // self.num_shards

    def part(self, items: list[T]) -> list[T]:
        lo, hi = self.bounds(len(items))
        return items[lo:hi]

    def __str__(self) -> str:
        return "" if self.num_shards == 1 else f" (part {self.shard_index} of {self.num_shards})"


def shards_line(written: int, skipped: int, elsewhere: int, split: Split) -> str:
    """What a stage run did with the shards, for its summary: '3 shards (part 0 of 2) (1 already done, 2 by another
    run)'."""
    by_another = f", {elsewhere} by another run" if elsewhere else ""
    return f"{written} shards{split} ({skipped} already done{by_another})"


@dataclass
class Tally:
    """What a shared loop found: shards done before it started, shards another run finished meanwhile, and the
    errors of the shards it refused as damaged."""

    done_before: int = 0
    done_elsewhere: int = 0
    refused: list[DatasetError] = field(default_factory=list)


def claimed(root: Path, stage: str, shards: list[T], name: Callable[[T], str], done: Callable[[T], bool],
            tally: Tally) -> Iterator[T]:
    """Yield each shard of `shards` that still needs `stage`, holding its claim while the caller works on it.

    Shards another run holds are passed over and come last: then this run waits for each claim and yields the
    shard only if its holder died before finishing it.
    """
    later = []
    for shard in shards:
        if done(shard):
            tally.done_before += 1
            continue
        with claim(root, name(shard), stage) as mine:
            if not mine:
                later.append(shard)
            elif done(shard):
                tally.done_elsewhere += 1
            else:
                yield shard
    for shard in later:
        with claim(root, name(shard), stage, wait=True):
            if done(shard):
                tally.done_elsewhere += 1
            else:
                yield shard


def stage_shards(ds: Dataset, stage: str, record: dict, split: Split, tally: Tally) -> Iterator[Shard]:
    """This run's part of the dataset's shards that still lack `stage` (its record from begin_stage), each claimed
    while the caller works on it and passed by the quick integrity check; damaged ones go to tally.refused."""
    for shard in claimed(ds.root, stage, split.part(ds.shards), lambda s: s.name,
                         lambda s: shard_has_stage(s.path, stage, record), tally):
        try:
            check_shard_quick(shard, ds.meta)
        except DatasetError as exc:
            tally.refused.append(exc)
            continue
        yield shard


def check_refused(tally: Tally, summary: object) -> None:
    """End a stage run that refused damaged shards with an error: the first problem, and what was done."""
    if tally.refused:
        first = tally.refused[0]
        more = f"; {len(tally.refused) - 1} more shard(s) refused" if len(tally.refused) > 1 else ""
        raise DatasetError(first.path, f"{first.message}{more}; the other shards were done: {summary}", first.fix)
