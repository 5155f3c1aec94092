"""The DexMV objects as the human-demo side needs them: names, YCB-Video ids, sizes, rest poses.

Sizes are DexMV's ``YCB_SIZE`` (unscaled, metres, in DexMV's object frame), read from the
simulator's table in ``envs/objects.py``. Rest orientations are DexMV's ``YCB_ORIENTATION``
(wxyz): the orientation each object has when it stands on the table at the start of a task.

``GRASP_SHAPES`` approximates each object by one primitive (a rounded box, an upright
cylinder or a capsule) for the synthetic generator's contact tests: fingertips are closed
until they touch this surface. They are approximations of the real meshes, fitted to the sizes.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from envs import objects as _sim_objects

# One source of truth for DexMV's object table: the simulator's (envs/objects.py).
_NAMES = ("mustard_bottle", "sugar_box", "tomato_soup_can", "large_clamp", "mug", "banana")

OBJECT_IDS: dict[str, int] = {n: _sim_objects.object_info(n).video_id for n in _NAMES}
ID_TO_OBJECT: dict[int, str] = {v: k for k, v in OBJECT_IDS.items()}

YCB_SIZE: dict[str, tuple[float, float, float]] = {n: _sim_objects.object_info(n).size for n in _NAMES}

YCB_ORIENTATION: dict[str, tuple[float, float, float, float]] = {
    n: _sim_objects.object_info(n).orientation for n in _NAMES
}

RELOCATE_OBJECTS: tuple[str, ...] = _sim_objects.RELOCATE_OBJECTS

# The relocate env builds its objects at scale 0.8 (DexMV's example configs).
RELOCATE_OBJECT_SCALE = 0.8


def check_object(name: str) -> str:
    """Returns ``name`` if it is a known object, else raises a ValueError listing them."""
    if name not in YCB_SIZE:
        raise ValueError(f"unknown object {name!r}; valid objects: {sorted(YCB_SIZE)}")
    return name


def object_from_id(object_id: int | str) -> str:
    """YCB-Video id (as DexMV's files key them, e.g. ``'5'``) -> object name."""
    try:
        key = int(object_id)
    except (TypeError, ValueError):
        key = None
    if key not in ID_TO_OBJECT:
        raise ValueError(
            f"unknown YCB-Video object id {object_id!r}; valid ids: "
            + ", ".join(f"{i} ({n})" for i, n in sorted(ID_TO_OBJECT.items()))
        )
    return ID_TO_OBJECT[key]


def rest_rotation(name: str) -> np.ndarray:
    """``[3, 3]`` rest orientation of ``name`` in the world (table) frame."""
    w, x, y, z = np.asarray(YCB_ORIENTATION[check_object(name)], float)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclasses.dataclass(frozen=True)
class GraspShape:
    """A primitive in the object frame used as the object's surface for contact tests.

    Attributes:
      kind: ``"box"`` (rounded box), ``"cylinder"`` (axis z) or ``"capsule"`` (axis y).
      half_extents: box half sizes; cylinder (r, r, h/2); capsule (r, half segment, r).
      rounding: edge radius of the rounded box (0 for the others).
      center: offset of the primitive from the object frame origin.
    """

    kind: Literal["box", "cylinder", "capsule"]
    half_extents: tuple[float, float, float]
    rounding: float = 0.0
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def scaled(self, s: float) -> "GraspShape":
        return GraspShape(
            self.kind,
            tuple(float(v) * s for v in self.half_extents),
            self.rounding * s,
            tuple(float(v) * s for v in self.center),
        )


def _half(name: str) -> tuple[float, float, float]:
    return tuple(0.5 * v for v in YCB_SIZE[name])


GRASP_SHAPES: dict[str, GraspShape] = {
    # The bottle's cross-section is an oval; a box rounded by a third of its width is close.
    "mustard_bottle": GraspShape("box", _half("mustard_bottle"), rounding=0.018),
    "sugar_box": GraspShape("box", _half("sugar_box"), rounding=0.002),
    "tomato_soup_can": GraspShape(
        "cylinder", (0.0339, 0.0339, 0.5 * YCB_SIZE["tomato_soup_can"][2])
    ),
    # Without the handle (which sticks out along the object x axis) the mug is a cylinder of
    # its y diameter, offset toward -x by half the handle's reach.
    "mug": GraspShape(
        "cylinder", (0.0465, 0.0465, 0.5 * YCB_SIZE["mug"][2]), center=(-0.0119, 0.0, 0.0)
    ),
    # The clamp lies flat; hands grip it across its 3.6 cm thickness at the handle bar.
    "large_clamp": GraspShape("box", (0.083, 0.025, 0.0182), rounding=0.004),
    # The banana lies flat along its y axis; a capsule through its thickest part.
    "banana": GraspShape("capsule", (0.0183, 0.07, 0.0183)),
}


def grasp_shape(name: str, scale: float = 1.0) -> GraspShape:
    return GRASP_SHAPES[check_object(name)].scaled(scale)


SHAPE_KINDS: tuple[str, ...] = ("box", "cylinder", "capsule")
