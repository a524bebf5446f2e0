"""An umbrella stand (a tube with a socket for the tip) and a closed umbrella standing in it."""
from __future__ import annotations

from dataclasses import dataclass

from echo_data.sim.mjcf import Asset, body, capsule, cylinder, free_joint, inertial, material, ring, site, sphere


@dataclass(frozen=True)
class UmbrellaSize:
    """Metres. The umbrella's frame has its origin at the tip, +z along the shaft."""

    stand_inner_radius: float = 0.032
    stand_wall: float = 0.006
    stand_height: float = 0.15
    stand_floor: float = 0.01
    canopy_radius: float = 0.022
    canopy_span: tuple[float, float] = (0.045, 0.22)
    shaft_radius: float = 0.006
    handle_radius: float = 0.013
    handle_span: tuple[float, float] = (0.28, 0.33)

    @property
    def rim_height(self) -> float:
        return self.stand_floor + self.stand_height

    @property
    def grasp_height(self) -> float:
        """Where the fingertips close on the handle, along the shaft from the tip: low enough that the palm
        (about 4.5 cm above the fingertips) clears the handle's end."""
        return self.handle_span[0] + 0.02


STAND_BODY, UMBRELLA_BODY, UMBRELLA_JOINT = "umbrella_stand", "umbrella", "umbrella_free"
TIP_SITE, TOP_SITE, HANDLE_SITE = "umbrella_tip", "umbrella_top", "umbrella_handle"


def stand_asset(size: UmbrellaSize = UmbrellaSize()) -> Asset:
    mats = material("stand_metal", "brass-ambra", rgba=(0.9, 0.8, 0.6, 1), texrepeat=(3, 3), specular=0.5)
    floor = cylinder("stand_floor", size.stand_inner_radius + size.stand_wall + 0.01, size.stand_floor / 2,
                     (0, 0, size.stand_floor / 2), "stand_metal")
    wall = ring("stand_wall", size.stand_inner_radius, size.stand_wall, size.stand_height, size.stand_floor,
                "stand_metal", staves=16)
    socket = ring("stand_socket", size.shaft_radius + 0.004, 0.004, 0.02, size.stand_floor, "stand_metal", staves=8)
    return Asset(assets=mats, bodies=[body(STAND_BODY, children=[floor, *wall, *socket])])


def umbrella_asset(size: UmbrellaSize = UmbrellaSize()) -> Asset:
    mats = (material("umbrella_fabric", "gray-felt", rgba=(0.85, 0.2, 0.25, 1), texrepeat=(3, 3))
            + material("umbrella_wood", "dark-wood", rgba=(1, 1, 1, 1), texrepeat=(2, 2))
            + material("umbrella_steel", "steel-brushed", rgba=(0.8, 0.8, 0.8, 1)))
    c0, c1 = size.canopy_span
    h0, h1 = size.handle_span
    cr = size.canopy_radius
    grip = {"friction": (1.5, 0.01, 0.001)}
    umbrella = body(UMBRELLA_BODY, children=[
        free_joint(UMBRELLA_JOINT),
        inertial(0.2, (1.6e-3, 1.6e-3, 6e-5), pos=(0, 0, 0.16)),
        sphere("umbrella_ferrule", size.shaft_radius, (0, 0, size.shaft_radius), "umbrella_steel"),
        cylinder("umbrella_shaft", size.shaft_radius, (h0 - 0.005) / 2, (0, 0, (h0 + 0.005) / 2), "umbrella_steel"),
        capsule("umbrella_canopy", cr, (c1 - c0) / 2 - cr, (0, 0, (c0 + c1) / 2), "umbrella_fabric"),
        cylinder("umbrella_canopy_cone", cr * 0.6, 0.015, (0, 0, c0 - 0.005), "umbrella_fabric"),
        cylinder("umbrella_handle_grip", size.handle_radius, (h1 - h0) / 2, (0, 0, (h0 + h1) / 2), "umbrella_wood",
                 **grip),
        site(TIP_SITE, (0, 0, 0)),
        site(TOP_SITE, (0, 0, h1)),
        site(HANDLE_SITE, (0, 0, size.grasp_height)),
    ])
    return Asset(assets=mats, bodies=[umbrella])
