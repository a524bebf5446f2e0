"""A wall hanger (base plate, upright board, peg toward local -x) and a picture frame hung on the peg by a loop."""
from __future__ import annotations

from dataclasses import dataclass

from echo_data.sim.mjcf import Asset, body, box, cylinder, free_joint, inertial, material, quat_y, site


@dataclass(frozen=True)
class FrameSize:
    """Metres. The picture frame's origin is its centre, its face normal is local -x, +z up."""

    board_half: tuple[float, float, float] = (0.01, 0.1, 0.17)
    board_x: float = 0.03
    peg_height: float = 0.27
    peg_radius: float = 0.007
    peg_length: float = 0.085
    outer_half: tuple[float, float] = (0.07, 0.055)  # y, z
    bar: float = 0.007  # half thickness of the frame's bars (x and in-plane)
    loop_half_width: float = 0.018
    loop_window: float = 0.04

    @property
    def board_front(self) -> float:
        return self.board_x - self.board_half[0]

    @property
    def loop_crossbar_z(self) -> float:
        """Centre height of the loop's crossbar above the frame centre."""
        return self.outer_half[1] + self.loop_window + 0.004

    def hung_centre(self) -> tuple[float, float, float]:
        """Where the frame's centre sits in the hanger frame when its loop rests on the peg's middle."""
        x = self.board_front - 0.5 * self.peg_length
        z = self.peg_height + self.peg_radius - (self.loop_crossbar_z - 0.004) + 0.001
        return (x, 0.0, z)

    def grasp_local(self) -> tuple[float, float, float]:
        """Fingertip point between the loop's posts (below the peg), in the frame's own coordinates."""
        return (0.0, 0.0, self.outer_half[1] + 0.35 * self.loop_window)


HANGER_BODY, FRAME_BODY, FRAME_JOINT, GRASP_SITE = "hanger", "picture_frame", "picture_frame_free", "frame_grasp"


def hanger_asset(size: FrameSize = FrameSize()) -> Asset:
    mats = (material("hanger_wood", "wood-varnished-panels", rgba=(1, 1, 1, 1), texrepeat=(2, 2))
            + material("hanger_metal", "steel-scratched", rgba=(0.7, 0.7, 0.72, 1)))
    bx, by, bz = size.board_half
    peg_x = size.board_front - size.peg_length / 2
    hanger = body(HANGER_BODY, children=[
        box("hanger_plate", (0.07, by, 0.006), (size.board_x - 0.04, 0, 0.006), "hanger_wood"),
        box("hanger_board", (bx, by, bz), (size.board_x, 0, bz + 0.012), "hanger_wood"),
        cylinder("hanger_peg", size.peg_radius, size.peg_length / 2, (peg_x, 0, size.peg_height), "hanger_metal",
                 quat=quat_y(90)),
    ])
    return Asset(assets=mats, bodies=[hanger])


def frame_asset(size: FrameSize = FrameSize()) -> Asset:
    mats = (material("frame_gilt", "brass-ambra", rgba=(0.95, 0.8, 0.5, 1), texrepeat=(2, 2))
            + material("frame_picture", "wood-tiles", rgba=(0.6, 0.8, 1.0, 1), texrepeat=(2, 2)))
    oy, oz = size.outer_half
    b = size.bar
    lw, crossbar_z = size.loop_half_width, size.loop_crossbar_z
    grip = {"friction": (2.0, 0.01, 0.001)}
    post_half = (size.loop_window + 0.008) / 2
    frame = body(FRAME_BODY, children=[
        free_joint(FRAME_JOINT),
        inertial(0.15, (2e-4, 1.5e-4, 2.5e-4)),
        box("frame_top", (b, oy, b), (0, 0, oz - b), "frame_gilt"),
        box("frame_bottom", (b, oy, b), (0, 0, -oz + b), "frame_gilt"),
        box("frame_left", (b, b, oz - 2 * b), (0, -oy + b, 0), "frame_gilt"),
        box("frame_right", (b, b, oz - 2 * b), (0, oy - b, 0), "frame_gilt"),
        box("frame_canvas", (0.002, oy - 2 * b, oz - 2 * b), (0.002, 0, 0), "frame_picture"),
        box("frame_loop_left", (0.004, 0.003, post_half), (0, -lw, oz + post_half - 0.001), "frame_gilt", **grip),
        box("frame_loop_right", (0.004, 0.003, post_half), (0, lw, oz + post_half - 0.001), "frame_gilt", **grip),
        box("frame_loop_top", (0.004, lw + 0.003, 0.004), (0, 0, crossbar_z), "frame_gilt"),
        site(GRASP_SITE, size.grasp_local()),
    ])
    return Asset(assets=mats, bodies=[frame])
