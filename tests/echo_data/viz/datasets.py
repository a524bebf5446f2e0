"""Small datasets for the drawing tests: a synthetic episode seen by an event sensor of another shape than the RGB."""
from pathlib import Path

from echo_data.store.episode import EventArrays
from echo_data.store.synthetic import synthetic_config, synthetic_episode
from echo_data.store.writer import DatasetWriter

RGB_SIZE = (32, 32)
EVENT_SIZE = (24, 32)  # 4:3, like a 640x480 sensor


def wide_sensor_dataset(root: Path, num_frames: int = 12) -> Path:
    """One synthetic episode, RGB 32x32, events cropped to the top 24 rows (a 32x24 event sensor)."""
    ep = synthetic_episode(0, seed=4, num_frames=num_frames, height=32, width=32, num_keysteps=3)
    keep = ep.events.y < EVENT_SIZE[0]
    ep.events = EventArrays(*(getattr(ep.events, k)[keep] for k in "txyp"))
    writer = DatasetWriter(root, synthetic_config(4, num_frames, 32, 32, 3), rgb_size=RGB_SIZE, event_size=EVENT_SIZE)
    writer.write_shard([ep])
    writer.finish()
    return Path(root)
