"""`echo-data info`: what a dataset holds, in total and per (task, EV)."""
from __future__ import annotations

import os
from pathlib import Path

from echo_data.store.reader import Dataset


def dataset_bytes(root: Path) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(root) for f in files)


def dataset_summary(root: Path | str) -> dict:
    """Counts for the whole dataset and per (task, ev); durations in seconds, sizes in bytes."""
    ds = Dataset(root)
    rows = ds.episodes.to_pylist()

    def totals(subset: list[dict]) -> dict:
        return {
            "episodes": len(subset),
            "frames": sum(r["num_frames"] for r in subset),
            "keysteps": sum(r["num_keysteps"] for r in subset),
            "events": sum(r["num_events"] for r in subset),
            "duration_s": round(sum(r["duration_us"] for r in subset) / 1e6, 3),
        }

    groups: dict[tuple[str, float], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["task"], r["ev"]), []).append(r)
    return {
        "path": str(ds.root),
        "format": f"{ds.meta['format']} v{ds.meta['version']}",
        "rgb_size": list(ds.rgb_size),
        "event_size": list(ds.event_size),
        "shards": len(ds.shards),
        "bytes": dataset_bytes(ds.root),
        "stages": sorted(ds.meta["stages"]),
        **totals(rows),
        "groups": [{"task": task, "ev": ev, **totals(g)} for (task, ev), g in sorted(groups.items())],
    }
