"""A table-top toilet: bowl, cistern at the back (local -x), and a seat hinged in front of the cistern."""
from __future__ import annotations

from dataclasses import dataclass

from echo_data.sim.mjcf import Asset, body, box, cylinder, hinge, inertial, material


@dataclass(frozen=True)
class ToiletSize:
    """Metres; the seat rests against its stop at `seat_up_deg` when raised."""

    bowl_radius: float = 0.07
    bowl_height: float = 0.11
    seat_half: tuple[float, float, float] = (0.075, 0.068, 0.006)
    tank_half: tuple[float, float, float] = (0.03, 0.08, 0.085)
    seat_up_deg: float = 100.0

    @property
    def hinge_local(self) -> tuple[float, float, float]:
        return (-self.bowl_radius, 0.0, self.bowl_height)

    @property
    def seat_length(self) -> float:
        return 2 * self.seat_half[0]


TOILET_BODY, SEAT_BODY, SEAT_JOINT = "toilet", "toilet_seat", "toilet_seat_hinge"
# Hinge to cistern front (m). The raised seat leans back past vertical, so its plate (15.8 cm long, 12 mm thick)
# reaches 3.9 cm behind the hinge at 100 deg: with less room the cistern pushes it forward and it falls shut.
TANK_GAP = 0.042


def toilet_asset(size: ToiletSize = ToiletSize()) -> Asset:
    """Hinge axis local -y: a positive angle raises the seat; 0 = down on the bowl."""
    r, h = size.bowl_radius, size.bowl_height
    sx, sy, sz = size.seat_half
    tx, ty, tz = size.tank_half
    hx, hy, hz = size.hinge_local
    tank_x = -r - tx - TANK_GAP
    mats = (material("toilet_ceramic", "ceramic", rgba=(0.95, 0.95, 0.95, 1), texrepeat=(2, 2), specular=0.5)
            + material("toilet_seat_mat", "pink-plaster", rgba=(0.9, 0.8, 0.75, 1), texrepeat=(2, 2))
            + material("toilet_water", "glass", rgba=(0.4, 0.6, 0.85, 1)))
    seat = body(SEAT_BODY, pos=(hx, hy, hz), children=[
        inertial(0.2, (3e-4, 4e-4, 6e-4), pos=(sx, 0, sz)),
        hinge(SEAT_JOINT, axis=(0, -1, 0), range_deg=(0, size.seat_up_deg), damping=0.05, frictionloss=0.02),
        box("toilet_seat_plate", (sx, sy, sz), (sx + 0.004, 0, sz), "toilet_seat_mat"),
        cylinder("toilet_seat_pivot", 0.008, sy * 0.8, (0, 0, sz), "toilet_ceramic", quat=(0.7071, 0.7071, 0, 0),
                 collide=False),
    ])
    toilet = body(TOILET_BODY, children=[
        cylinder("toilet_bowl", r, h / 2, (0, 0, h / 2), "toilet_ceramic"),
        box("toilet_bowl_front", (r * 0.6, r * 0.8, h / 2), (r * 0.45, 0, h / 2), "toilet_ceramic"),
        cylinder("toilet_water_disc", r * 0.7, 0.001, (0.01, 0, h + 0.0005), "toilet_water", collide=False),
        box("toilet_tank", (tx, ty, tz), (tank_x, 0, tz), "toilet_ceramic"),
        box("toilet_tank_lid", (tx + 0.005, ty + 0.005, 0.006), (tank_x, 0, 2 * tz + 0.006), "toilet_seat_mat"),
        seat,
    ])
    return Asset(assets=mats, bodies=[toilet])
