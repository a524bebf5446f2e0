"""A watering can (body, raised spout along local +x, arched handle on top), a plant pot, and water drops."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from echo_data.sim.mjcf import Asset, body, box, cylinder, free_joint, inertial, material, quat_y, ring, site, sphere


@dataclass(frozen=True)
class WateringSize:
    """Metres. The can's origin is its base centre; the pot's is its base centre."""

    can_radius: float = 0.038
    can_height: float = 0.09
    spout_radius: float = 0.006
    spout_length: float = 0.11
    spout_rise_deg: float = 40.0
    handle_height: float = 0.125
    handle_half_length: float = 0.028
    pot_inner_radius: float = 0.06
    pot_wall: float = 0.008
    pot_height: float = 0.075
    pot_floor: float = 0.02
    drop_radius: float = 0.005
    num_drops: int = 16

    @property
    def spout_base(self) -> np.ndarray:
        return np.array([self.can_radius - 0.008, 0.0, 0.35 * self.can_height])

    @property
    def spout_dir(self) -> np.ndarray:
        a = np.deg2rad(self.spout_rise_deg)
        return np.array([np.cos(a), 0.0, np.sin(a)])

    @property
    def spout_tip(self) -> np.ndarray:
        return self.spout_base + self.spout_length * self.spout_dir

    @property
    def rim_height(self) -> float:
        return self.pot_floor + self.pot_height


CAN_BODY, CAN_JOINT, POT_BODY = "watering_can", "watering_can_free", "plant_pot"
HANDLE_SITE, SPOUT_TIP_SITE, SPOUT_BASE_SITE = "can_handle", "can_spout_tip", "can_spout_base"


def drop_body(i: int) -> str:
    return f"water_drop{i}"


def drop_joint(i: int) -> str:
    return f"water_drop{i}_free"


def can_asset(size: WateringSize = WateringSize()) -> Asset:
    mats = (material("can_metal", "steel-scratched", rgba=(0.35, 0.65, 0.45, 1), texrepeat=(3, 3), specular=0.5)
            + material("can_handle_mat", "dark-wood", rgba=(1, 1, 1, 1)))
    r, h = size.can_radius, size.can_height
    hl, hz = size.handle_half_length, size.handle_height
    post = (hz - h) / 2
    mid = size.spout_base + 0.5 * size.spout_length * size.spout_dir
    spout_quat = quat_y(90 - size.spout_rise_deg)
    grip = {"friction": (2.0, 0.01, 0.001)}
    can = body(CAN_BODY, children=[
        free_joint(CAN_JOINT),
        inertial(0.25, (2.5e-4, 2.5e-4, 1.8e-4), pos=(0, 0, h / 2)),
        cylinder("can_body", r, h / 2, (0, 0, h / 2), "can_metal"),
        cylinder("can_spout", size.spout_radius, size.spout_length / 2, mid, "can_metal", quat=spout_quat),
        box("can_handle_front", (0.005, 0.006, post), (hl - 0.005, 0, h + post), "can_handle_mat"),
        box("can_handle_back", (0.005, 0.006, post), (-hl + 0.005, 0, h + post), "can_handle_mat"),
        box("can_handle_bar", (hl, 0.007, 0.006), (0, 0, hz), "can_handle_mat", **grip),
        site(HANDLE_SITE, (0, 0, hz)),
        site(SPOUT_TIP_SITE, size.spout_tip),
        site(SPOUT_BASE_SITE, size.spout_base),
    ])
    return Asset(assets=mats, bodies=[can])


def pot_asset(size: WateringSize = WateringSize()) -> Asset:
    mats = (material("pot_clay", "clay", rgba=(0.85, 0.5, 0.35, 1), texrepeat=(3, 3))
            + material("pot_soil", "dirt", rgba=(0.6, 0.45, 0.3, 1), texrepeat=(2, 2))
            + material("plant_leaf", "green-wood", rgba=(0.4, 0.9, 0.4, 1)))
    ri, fl = size.pot_inner_radius, size.pot_floor
    leaves = [sphere(f"plant_leaf{i}", 0.016, (0.024 * np.cos(a), 0.024 * np.sin(a), fl + 0.06 + 0.008 * (i % 2)),
                     "plant_leaf", collide=False)
              for i, a in enumerate(np.linspace(0, 2 * np.pi, 5, endpoint=False))]
    leaves.append(sphere("plant_crown", 0.018, (0, 0, fl + 0.08), "plant_leaf", collide=False))
    pot = body(POT_BODY, children=[
        cylinder("pot_floor", ri + size.pot_wall, fl / 2, (0, 0, fl / 2), "pot_soil"),
        *ring("pot_wall", ri, size.pot_wall, size.pot_height, fl, "pot_clay", staves=16),
        cylinder("plant_stem", 0.005, 0.035, (0, 0, fl + 0.035), "plant_leaf", collide=False),
        *leaves,
    ])
    return Asset(assets=mats, bodies=[pot])


def drops_asset(size: WateringSize = WateringSize()) -> Asset:
    """Free spheres parked on the floor behind the robot until the spout releases them."""
    mats = material("water", None, rgba=(0.3, 0.55, 1.0, 1), specular=0.8, shininess=0.8)
    bodies = [body(drop_body(i), pos=parked_drop(i, size), children=[
        free_joint(drop_joint(i)),
        inertial(5e-4, (5e-9, 5e-9, 5e-9)),
        sphere(f"water_drop{i}_geom", size.drop_radius, material_name="water"),
    ]) for i in range(size.num_drops)]
    return Asset(assets=mats, bodies=bodies)


def parked_drop(i: int, size: WateringSize = WateringSize()) -> tuple[float, float, float]:
    return (-1.4, -0.6 + 0.04 * i, size.drop_radius)
