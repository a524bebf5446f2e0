"""Every picture the toolkit draws: event frames and voxel volumes (ON red, OFF blue), per-episode contact sheets,
the closed-loop evaluation's sheet of decisions and H.264 episode videos with labels and an ON/OFF legend."""
from echo_data.viz.colours import BACKGROUND_RGB, OFF_RGB, ON_RGB, event_frame, voxel_image
from echo_data.viz.sheet import contact_sheet, decision_sheet, external_views, write_png
from echo_data.viz.video import episode_video

__all__ = ["BACKGROUND_RGB", "OFF_RGB", "ON_RGB", "contact_sheet", "decision_sheet", "episode_video", "event_frame",
           "external_views", "voxel_image", "write_png"]
