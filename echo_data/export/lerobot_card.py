"""The README.md dataset card of a LeRobot export: Hub metadata, what every feature holds, how to load it."""
from __future__ import annotations

import json

from echo_data.export import lerobot_format as fmt


def _front_matter(license_id: str | None) -> str:
    lines = ["---"]
    if license_id:
        lines.append(f"license: {license_id}")
    lines += ["task_categories:", "- robotics", "tags:", "- LeRobot", "- event-camera", "- echo-toolkit",
              "configs:", "- config_name: default", "  data_files: data/*/*.parquet", "---"]
    return "\n".join(lines)


def dataset_card(info: dict, repo_id: str, license_id: str | None, ds, rows: list[dict]) -> str:
    """Markdown: front matter for the Hub, a summary, the features and their meaning, loading code, info.json."""
    echo = info["echo"]
    feats = info["features"]
    tasks = sorted({t for r in rows for t in r["tasks"]})
    lighting = sorted({r["echo/ev"] for r in rows})
    state = ", ".join(feats[fmt.STATE]["names"])
    action = ", ".join(feats[fmt.ACTION]["names"])
    events_row = (f"| `{fmt.EVENTS}` | float32 {tuple(feats[fmt.EVENTS]['shape'])} | {echo[fmt.EVENTS]} |\n"
                  if fmt.EVENTS in feats else "")
    height, width = feats[fmt.WRIST]["shape"][:2]
    return f"""{_front_matter(license_id)}

# {repo_id}

Wrist-camera manipulation episodes with a wrist event camera, exported from an ECHO format v1 dataset
(`{ds.root.name}`, source `{echo['source']['source']}`) by `echo-data export-lerobot`.
{info['total_episodes']} episodes, {info['total_frames']} frames at {info['fps']} fps; lighting (EV relative to
normal light): {', '.join(f'{ev:g}' for ev in lighting)}; event sensor {echo['event_sensor_size'][1]}x{echo['event_sensor_size'][0]}.

Tasks: {'; '.join(tasks)}

## Features

| feature | type | meaning |
|---|---|---|
| `{fmt.WRIST}` | H.264 video {width}x{height} | the wrist RGB camera |
| `{fmt.STATE}` | float32 ({len(feats[fmt.STATE]['names'])},) | {state}. {echo[fmt.STATE]} |
| `{fmt.ACTION}` | float32 ({len(feats[fmt.ACTION]['names'])},) | {action}: {echo[fmt.ACTION]} |
{events_row}| `{fmt.T_US}` | int64 | the frame's time, integer microseconds from the episode start |
| `timestamp` | float32 | seconds: {echo['timestamp']} |

Raw events (not read by LeRobot): `{info['events_path']}`. {echo['events']}.
The episodes table (`meta/episodes/`) also holds each episode's id in the source dataset (`echo/episode`), its
task name, lighting (`echo/ev`), seed, success and keystep frames (`echo/keystep_frames`, the scripted
demonstration's waypoints; the first is frame 0).

## Loading

```python
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ds = LeRobotDataset("{repo_id}")
frame = ds[0]   # observation.images.wrist (3, H, W) float in [0, 1], observation.state, action, ...
```

```python
import pyarrow.parquet as pq
events = pq.read_table("{fmt.EVENTS_PATH.format(chunk_index=0, file_index=0)}")   # episode_index, t_us, x, y, p
```

## meta/info.json

```json
{json.dumps(info, indent=2)}
```
"""
