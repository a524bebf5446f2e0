"""A table-top fridge: an open-front cabinet facing local -x with a door on a vertical hinge at its +y edge."""
from __future__ import annotations

from dataclasses import dataclass

from echo_data.sim.mjcf import Asset, body, box, cylinder, hinge, inertial, material


@dataclass(frozen=True)
class FridgeSize:
    """Outer half extents of the cabinet (m), wall and door thickness, and the door's stop angle."""

    half: tuple[float, float, float] = (0.08, 0.09, 0.13)
    wall: float = 0.01
    door_half_thickness: float = 0.008
    door_max_deg: float = 100.0

    @property
    def hinge_local(self) -> tuple[float, float, float]:
        """Bottom end of the hinge line, at the front +y corner just outside the cabinet."""
        hx, hy, _ = self.half
        return (-hx - self.door_half_thickness, hy, 0.0)

    @property
    def door_width(self) -> float:
        return 2 * self.half[1]

    @property
    def door_height(self) -> float:
        return 2 * self.half[2]


FRIDGE_BODY, DOOR_BODY, DOOR_JOINT = "fridge", "fridge_door", "fridge_door_hinge"


def fridge_asset(size: FridgeSize = FridgeSize()) -> Asset:
    """Door hinge axis is local -z, so a positive angle swings the door out toward -x; 0 = closed."""
    hx, hy, hz = size.half
    w, t = size.wall, size.door_half_thickness
    gx, gy, gz = size.hinge_local
    mats = (material("fridge_shell", "white-plaster", rgba=(0.92, 0.93, 0.95, 1), texrepeat=(2, 2))
            + material("fridge_inside", "gray-plaster", rgba=(0.7, 0.75, 0.8, 1), texrepeat=(2, 2))
            + material("fridge_handle", "steel-scratched", rgba=(0.6, 0.6, 0.62, 1))
            + material("fridge_food", "red-wood", rgba=(1, 0.6, 0.4, 1)))
    door = body(DOOR_BODY, pos=(gx, gy, gz), children=[
        inertial(0.4, (3e-3, 2e-3, 1e-3), pos=(0, -hy, hz)),
        hinge(DOOR_JOINT, axis=(0, 0, -1), range_deg=(0, size.door_max_deg), damping=0.1, frictionloss=0.03),
        box("fridge_door_panel", (t, hy, hz), (0, -hy, hz), "fridge_shell"),
        box("fridge_door_seal", (0.001, hy * 0.9, hz * 0.92), (t + 0.001, -hy, hz), "fridge_inside", collide=False),
        cylinder("fridge_door_handle", 0.006, hz * 0.3, (-t - 0.014, -1.75 * hy, hz * 0.9), "fridge_handle"),
        box("fridge_handle_top", (0.008, 0.004, 0.004), (-t - 0.007, -1.75 * hy, hz * 1.2), "fridge_handle"),
        box("fridge_handle_bottom", (0.008, 0.004, 0.004), (-t - 0.007, -1.75 * hy, hz * 0.6), "fridge_handle"),
    ])
    cabinet = body(FRIDGE_BODY, children=[
        box("fridge_back", (w / 2, hy, hz), (hx - w / 2, 0, hz), "fridge_shell"),
        box("fridge_left", (hx, w / 2, hz), (0, -hy + w / 2, hz), "fridge_shell"),
        box("fridge_right", (hx, w / 2, hz), (0, hy - w / 2, hz), "fridge_shell"),
        box("fridge_top", (hx, hy, w / 2), (0, 0, 2 * hz - w / 2), "fridge_shell"),
        box("fridge_bottom", (hx, hy, w / 2), (0, 0, w / 2), "fridge_inside"),
        box("fridge_shelf", (hx - w, hy - w, 0.003), (0, 0, hz), "fridge_inside"),
        box("fridge_back_inner", (0.001, hy - w, hz - w), (hx - w - 0.001, 0, hz), "fridge_inside", collide=False),
        cylinder("fridge_bottle", 0.018, 0.04, (0.02, -0.03, hz + 0.043), "fridge_food", collide=False),
        box("fridge_box", (0.025, 0.03, 0.02), (0.02, 0.03, w + 0.02), "fridge_food", collide=False),
        door,
    ])
    return Asset(assets=mats, bodies=[cabinet])
