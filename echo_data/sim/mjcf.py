"""A few MJCF element builders for procedural assets made of primitives. Lengths in metres, angles in degrees."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np


def _vec(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


@dataclass
class Asset:
    """MJCF fragments of one procedural object: <asset> children and top-level <worldbody> bodies."""

    assets: list[ET.Element] = field(default_factory=list)
    bodies: list[ET.Element] = field(default_factory=list)

    def extend(self, other: "Asset") -> "Asset":
        self.assets += other.assets
        self.bodies += other.bodies
        return self


def robosuite_texture(name: str) -> str:
    """Absolute path of one of robosuite's bundled PNG textures, e.g. "dark-wood"."""
    from robosuite.utils.mjcf_utils import xml_path_completion

    return xml_path_completion(f"textures/{name}.png")


def material(name: str, texture: str | None = None, rgba=(1, 1, 1, 1), texrepeat=(1, 1), specular=0.3,
             shininess=0.1) -> list[ET.Element]:
    """A material, textured with a robosuite texture name when `texture` is given (cube-mapped).

    Textured materials are what give an event camera something to see; flat colours only fire at edges.
    """
    elements = []
    attrs = {"name": name, "rgba": _vec(rgba), "specular": _vec(specular), "shininess": _vec(shininess),
             "reflectance": "0"}
    if texture is not None:
        elements.append(ET.Element("texture", {"name": f"{name}_tex", "type": "cube", "file": robosuite_texture(texture)}))
        attrs.update(texture=f"{name}_tex", texrepeat=_vec(texrepeat))
    elements.append(ET.Element("material", attrs))
    return elements


def body(name: str, pos=(0, 0, 0), quat=None, children=()) -> ET.Element:
    """A body; `quat` is MuJoCo's wxyz."""
    el = ET.Element("body", {"name": name, "pos": _vec(pos)})
    if quat is not None:
        el.set("quat", _vec(quat))
    el.extend(children)
    return el


def _geom(name: str, kind: str, size, pos, material_name, quat, collide: bool, **extra) -> ET.Element:
    attrs = {"name": name, "type": kind, "size": _vec(size), "pos": _vec(pos), "group": "1"}
    if material_name is not None:
        attrs["material"] = material_name
    if quat is not None:
        attrs["quat"] = _vec(quat)
    if not collide:
        attrs.update(contype="0", conaffinity="0")
    attrs.update({k: _vec(v) if not isinstance(v, str) else v for k, v in extra.items()})
    return ET.Element("geom", attrs)


def box(name: str, half_size, pos=(0, 0, 0), material_name=None, quat=None, collide=True, **extra) -> ET.Element:
    return _geom(name, "box", half_size, pos, material_name, quat, collide, **extra)


def cylinder(name: str, radius: float, half_length: float, pos=(0, 0, 0), material_name=None, quat=None,
             collide=True, **extra) -> ET.Element:
    """A cylinder along its local z axis (rotate it with `quat`)."""
    return _geom(name, "cylinder", (radius, half_length), pos, material_name, quat, collide, **extra)


def capsule(name: str, radius: float, half_length: float, pos=(0, 0, 0), material_name=None, quat=None,
            collide=True, **extra) -> ET.Element:
    return _geom(name, "capsule", (radius, half_length), pos, material_name, quat, collide, **extra)


def sphere(name: str, radius: float, pos=(0, 0, 0), material_name=None, collide=True, **extra) -> ET.Element:
    return _geom(name, "sphere", (radius,), pos, material_name, None, collide, **extra)


def hinge(name: str, axis, pos=(0, 0, 0), range_deg=(0, 90), damping=0.5, frictionloss=0.0,
          armature: float = 0.01) -> ET.Element:
    """A limited hinge joint; `range_deg` in degrees, stored in radians (robosuite compiles with angle="radian").
    The armature (kg m^2) keeps light panels stable when the fingers squeeze them."""
    lo, hi = np.deg2rad(range_deg)
    return ET.Element("joint", {"name": name, "type": "hinge", "axis": _vec(axis), "pos": _vec(pos),
                                "limited": "true", "range": _vec((lo, hi)), "damping": _vec(damping),
                                "frictionloss": _vec(frictionloss), "armature": _vec(armature)})


def free_joint(name: str) -> ET.Element:
    return ET.Element("freejoint", {"name": name})


def inertial(mass: float, diag=(1e-4, 1e-4, 1e-4), pos=(0, 0, 0)) -> ET.Element:
    return ET.Element("inertial", {"pos": _vec(pos), "mass": _vec(mass), "diaginertia": _vec(diag)})


def site(name: str, pos=(0, 0, 0), size=0.005) -> ET.Element:
    """An invisible reference point the planner reads."""
    return ET.Element("site", {"name": name, "pos": _vec(pos), "size": _vec(size), "rgba": "0 0 0 0", "group": "5"})


def quat_y(deg: float) -> np.ndarray:
    """wxyz rotation about +y."""
    h = np.deg2rad(deg) / 2
    return np.array([np.cos(h), 0.0, np.sin(h), 0.0])


def quat_z(deg: float) -> np.ndarray:
    """wxyz rotation about +z."""
    h = np.deg2rad(deg) / 2
    return np.array([np.cos(h), 0.0, 0.0, np.sin(h)])


def ring(prefix: str, inner_radius: float, wall: float, height: float, z0: float, material_name: str,
         staves: int = 16) -> list[ET.Element]:
    """An open-top cylindrical wall of `staves` boxes standing on z0 (a pot or a stand)."""
    r = inner_radius + wall / 2
    half_w = r * np.tan(np.pi / staves) + wall / 2
    out = []
    for i in range(staves):
        a = 2 * np.pi * i / staves
        out.append(box(f"{prefix}_stave{i}", (wall / 2, half_w, height / 2), (r * np.cos(a), r * np.sin(a), z0 + height / 2),
                       material_name, quat=quat_z(np.rad2deg(a))))
    return out
