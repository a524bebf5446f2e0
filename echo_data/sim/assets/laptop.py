"""A laptop: a base on the table and a lid on a hinge along the base's near edge (local -x)."""
from __future__ import annotations

from dataclasses import dataclass

from echo_data.sim.mjcf import Asset, body, box, hinge, inertial, material


@dataclass(frozen=True)
class LaptopSize:
    """Half extents (m); the lid opens up to `max_open_deg` from closed."""

    base_half: tuple[float, float, float] = (0.11, 0.085, 0.009)
    lid_half_thickness: float = 0.005
    max_open_deg: float = 105.0

    @property
    def hinge_local(self) -> tuple[float, float, float]:
        """Hinge line position in the laptop frame (on the base's top, near edge)."""
        return (-self.base_half[0], 0.0, 2 * self.base_half[2])

    @property
    def lid_length(self) -> float:
        return 2 * self.base_half[0]


LAPTOP_BODY, LID_BODY, LID_JOINT = "laptop", "laptop_lid", "laptop_lid_hinge"


def laptop_asset(size: LaptopSize = LaptopSize()) -> Asset:
    """Hinge axis is local -y, so a positive joint angle lifts the lid; 0 = closed."""
    bx, by, bz = size.base_half
    t = size.lid_half_thickness
    hx, hy, hz = size.hinge_local
    mats = (material("laptop_shell", "steel-brushed", rgba=(0.75, 0.75, 0.78, 1), texrepeat=(2, 2))
            + material("laptop_keys", "gray-felt", rgba=(0.25, 0.25, 0.28, 1), texrepeat=(4, 4))
            + material("laptop_screen", "blue-wood", rgba=(0.5, 0.6, 0.9, 1), texrepeat=(2, 2)))
    lid = body(LID_BODY, pos=(hx, hy, hz), children=[
        inertial(0.25, (4e-4, 1e-3, 1e-3), pos=(bx, 0, t)),
        hinge(LID_JOINT, axis=(0, -1, 0), range_deg=(0, size.max_open_deg), damping=0.05, frictionloss=0.02),
        box("laptop_lid_shell", (bx, by, t), (bx, 0, t), "laptop_shell", friction=(1.0, 0.005, 0.0001)),
        box("laptop_lid_screen", (bx * 0.9, by * 0.88, 0.001), (bx, 0, -0.0005), "laptop_screen", collide=False),
    ])
    base = body(LAPTOP_BODY, children=[
        box("laptop_base_shell", (bx, by, bz), (0, 0, bz), "laptop_shell"),
        box("laptop_keyboard", (bx * 0.75, by * 0.85, 0.001), (bx * 0.1, 0, 2 * bz + 0.0005), "laptop_keys",
            collide=False),
        lid,
    ])
    return Asset(assets=mats, bodies=[base])
