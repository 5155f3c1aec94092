"""DexMV scenes built with ``mujoco.MjSpec`` from the Adroit model of gymnasium-robotics.

The gymnasium ``adroit_relocate.xml`` is loaded as a spec and edited in code to match DexMV's
variant (no copied XML): DexMV's table (1.2 x 1.2 m, top at z = 0), its larger palm box and
forearm capsule, no second palm box, elliptic friction cones, no ball object and no target
site. Then the task adds its objects (``envs.objects``) and a set of sensors that the task
logic reads through either physics backend (``envs.physics``).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Sequence

import mujoco
import numpy as np

import importlib.util

# Located without importing gymnasium_robotics (its import prints unrelated warnings).
ADROIT_DIR = os.path.join(
    os.path.dirname(importlib.util.find_spec("gymnasium_robotics").origin),
    "envs", "assets", "adroit_hand",
)

HAND_JOINTS = (
    "ARTx", "ARTy", "ARTz", "ARRx", "ARRy", "ARRz", "WRJ1", "WRJ0",
    "FFJ3", "FFJ2", "FFJ1", "FFJ0", "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)
NUM_HAND_JOINTS = len(HAND_JOINTS)
PALM_SITE = "S_grasp"
HAND_ROOT_BODY = "forearm"
FINGERTIP_SITES = ("S_thtip", "S_fftip", "S_mftip", "S_rftip", "S_lftip")

# DexMV's edits of the hand's collision geometry (reference section 1.1): (size, pos).
DEXMV_PALM_BOX = ((0.052, 0.015, 0.06), (-0.008, 0.0, 0.038))
DEXMV_FOREARM_CAPSULE = (0.06, 0.043)
DEXMV_TABLE = dict(half_size=(0.6, 0.6, 0.025), friction=(1.0, 0.5, 0.01))
# DexMV's adroit_relocate.xml gives WRJ0 the finger joints' damping and armature; the
# gymnasium model gives it WRJ1's (0.5, 0.005). This one difference halves the success of
# DexMV's released policies on several objects.
DEXMV_WRJ0 = dict(damping=0.05, armature=0.001)


@dataclasses.dataclass(frozen=True)
class SensorLayout:
    """Where each named quantity sits in ``sensordata`` (slices into the flat vector)."""

    slices: dict
    contacts: tuple = ()  # (name, subtree1 body, body2) of each contact-count sensor

    def get(self, sensordata, name: str):
        start, stop = self.slices[name]
        return sensordata[..., start:stop]


def load_adroit_spec() -> mujoco.MjSpec:
    """The gymnasium Adroit relocate scene as an editable spec (ball object and target removed)."""
    path = os.path.join(ADROIT_DIR, "adroit_relocate.xml")
    spec = mujoco.MjSpec.from_file(path)
    spec.delete(spec.body("Object"))
    spec.delete(spec.site("target"))
    spec.delete(spec.body("vive_tracker"))  # an unused mocap marker of the teleoperation setup
    for sensor in list(spec.sensors):  # touch sensors DexMV does not read; tasks add their own
        spec.delete(sensor)
    return spec


def apply_dexmv_hand_edits(spec: mujoco.MjSpec, *, variant: str = "relocate") -> None:
    """DexMV's collision edits of the hand and its table (in place).

    ``variant`` "relocate"/"place" drop the second palm box as DexMV's relocate model does;
    "pour" keeps it (DexMV's ``adroit_pour.xml`` has ``C_palm1``).
    """
    palm = spec.geom("C_palm0")
    palm.size = np.array(DEXMV_PALM_BOX[0])
    palm.pos = np.array(DEXMV_PALM_BOX[1])
    if variant != "pour":
        spec.delete(spec.geom("C_palm1"))
    forearm = spec.geom("C_forearm1")
    forearm.size = np.array([DEXMV_FOREARM_CAPSULE[0], DEXMV_FOREARM_CAPSULE[1], 0.0])
    table = spec.body("table")
    box = table.first_geom()
    box.name = "table_top"
    box.size = np.array(DEXMV_TABLE["half_size"])
    box.pos = np.array([0.0, 0.0, -DEXMV_TABLE["half_size"][2]])
    box.friction = np.array(DEXMV_TABLE["friction"])
    # The gymnasium legs stand at +-0.4: move them under the larger top's corners.
    for g in table.geoms[1:]:
        g.pos = np.array([np.sign(g.pos[0]) * 0.55, np.sign(g.pos[1]) * 0.55, g.pos[2]])
    wrj0 = spec.joint("WRJ0")
    wrj0.damping = np.array([DEXMV_WRJ0["damping"], 0.0, 0.0])  # MuJoCo 4: (linear, 2 nonlinear terms)
    wrj0.armature = DEXMV_WRJ0["armature"]
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC


def add_sensors(spec: mujoco.MjSpec, entries: Sequence[tuple]) -> SensorLayout:
    """Adds sensors and returns their layout in ``sensordata``.

    Args:
      entries: ``(name, kind, target)`` with kind one of ``"site_pos"``, ``"body_pos"``,
        ``"body_quat"``, ``"contact"`` (target = (subtree1, body2): number of contacts found).
    """
    slices = {}
    contacts = []
    offset = 0
    for name, kind, target in entries:
        s = spec.add_sensor()
        s.name = name
        if kind == "site_pos":
            s.type = mujoco.mjtSensor.mjSENS_FRAMEPOS
            s.objtype, s.objname, dim = mujoco.mjtObj.mjOBJ_SITE, target, 3
        elif kind == "body_pos":
            s.type = mujoco.mjtSensor.mjSENS_FRAMEPOS
            s.objtype, s.objname, dim = mujoco.mjtObj.mjOBJ_XBODY, target, 3
        elif kind == "body_quat":
            s.type = mujoco.mjtSensor.mjSENS_FRAMEQUAT
            s.objtype, s.objname, dim = mujoco.mjtObj.mjOBJ_XBODY, target, 4
        elif kind == "contact":
            s.type = mujoco.mjtSensor.mjSENS_CONTACT
            s.objtype, s.objname = mujoco.mjtObj.mjOBJ_XBODY, target[0]  # subtree
            s.reftype, s.refname = mujoco.mjtObj.mjOBJ_BODY, target[1]
            s.intprm = np.array([1, 0, 1])  # data=found, reduce=none, num=1
            contacts.append((name, target[0], target[1]))
            dim = 1
        else:
            raise ValueError(f"unknown sensor kind {kind!r}")
        slices[name] = (offset, offset + dim)
        offset += dim
    return SensorLayout(slices, tuple(contacts))


def mjx_compatible(spec: mujoco.MjSpec) -> None:
    """Replaces contact sensors (body matching is not in MJX) by same-size placeholders.

    The MJX backend then writes the contact counts itself (see ``contact_masks``), so the
    ``sensordata`` layout is identical on both backends.
    """
    for s in spec.sensors:
        if s.type == mujoco.mjtSensor.mjSENS_CONTACT:
            s.type = mujoco.mjtSensor.mjSENS_CLOCK
            s.objtype, s.objname = mujoco.mjtObj.mjOBJ_UNKNOWN, ""
            s.reftype, s.refname = mujoco.mjtObj.mjOBJ_UNKNOWN, ""
            s.intprm = np.zeros(3, np.int32)


def subtree_bodies(model: mujoco.MjModel, root: int) -> np.ndarray:
    """Body ids in the subtree rooted at ``root`` (inclusive)."""
    inside = np.zeros(model.nbody, bool)
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root:
            a = model.body_parentid[a]
        inside[b] = a == root
    return np.nonzero(inside)[0]


def contact_masks(model: mujoco.MjModel, layout: SensorLayout) -> list:
    """``(sensordata index, geom mask of subtree1 [ngeom], geom mask of body2 [ngeom])``."""
    out = []
    for name, subtree, body in layout.contacts:
        bodies1 = subtree_bodies(model, model.body(subtree).id)
        mask1 = np.isin(model.geom_bodyid, bodies1)
        mask2 = model.geom_bodyid == model.body(body).id
        out.append((layout.slices[name][0], mask1, mask2))
    return out


def hand_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Collision geoms of the hand (``C_*``)."""
    return np.array([i for i in range(model.ngeom)
                     if (model.geom(i).name or "").startswith("C_")], np.int32)
