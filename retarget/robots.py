"""Robot hands as data: joint names, retargeting links and initialisation tables.

One :class:`RobotSpec` per robot holds everything the retargeting code needs to know about a
hand besides its MuJoCo model: which joints are the robot's ``q``, which of them form the arm,
which bodies/sites play the palm, finger tips and middle phalanges, which human keypoints they
correspond to, and the tables of the q0 heuristics. Nothing here is hard-wired into the solver,
so another hand is another spec.
"""

from __future__ import annotations

import dataclasses

# Human hand: 21 keypoints, OpenPose / MediaPipe order (docs/conventions.md).
HUMAN_WRIST = 0
HUMAN_TIPS = (4, 8, 12, 16, 20)  # thumb, index, middle, ring, little
HUMAN_MIDDLES = (2, 6, 10, 14, 18)  # thumb MCP, index..little PIP (DexMV / dex-retargeting)
# Keypoints that span the palm; they define the hand frame on both sides (see kinematics.hand_frame).
# Ring rather than little MCP: the little metacarpal cups (Adroit's LFJ4), the ring one barely moves.
HUMAN_PALM_FRAME = (0, 5, 9, 13)  # wrist, index MCP, middle MCP, ring MCP


@dataclasses.dataclass(frozen=True)
class Link:
    """A robot point: a body origin (``kind="body"``) or a site (``kind="site"``)."""

    name: str
    kind: str = "body"

    def __post_init__(self):
        if self.kind not in ("body", "site"):
            raise ValueError(f"Link {self.name!r}: kind must be 'body' or 'site', got {self.kind!r}")


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """Everything retargeting needs to know about one robot hand (besides its MjModel).

    Attributes:
      name: robot name.
      joints: names of the robot's ``q`` joints, in ``q`` order (= actuator order for Adroit).
      arm_joints: the leading joints that carry the hand (solved from the wrist pose, or held fixed
        for hand-only tracks).
      palm: the body whose origin and frame stand for the human wrist (origin of every TSV).
      tips: finger-tip links, thumb, index, middle, ring, little (human 4, 8, 12, 16, 20).
      middles: middle-phalanx links, same finger order (human 2, 6, 10, 14, 18).
      palm_frame_links: robot points that play the human palm-frame keypoints
        ``HUMAN_PALM_FRAME`` (wrist, index MCP, middle MCP, ring MCP); rigid on the palm.
      keypoint_links: the robot link that plays each of the 21 human keypoints (synthetic
        demonstrations and q0 checks).
      grasp_site: palm reference site of the env observations.
      keypoint_chains: per hand joint name, the human keypoints (a, b, c) whose bones a->b and
        b->c bend about that joint; used by the keypoint q0 heuristic. Joints without an entry
        start at the value nearest 0 inside their range.
      mano_projection: per hand joint name, (MANO frame index, axis in the parent-relative MANO
        frame): DexMV's chain matching table (``get_robot_joint_pos_from_hand_frame``).
    """

    name: str
    joints: tuple[str, ...]
    arm_joints: tuple[str, ...]
    palm: str
    tips: tuple[Link, ...]
    middles: tuple[Link, ...]
    palm_frame_links: tuple[Link, ...]
    keypoint_links: tuple[Link, ...]
    grasp_site: str
    keypoint_chains: tuple[tuple[str, tuple[int, int, int]], ...]
    mano_projection: tuple[tuple[str, tuple[int, tuple[float, float, float]]], ...]

    @property
    def hand_joints(self) -> tuple[str, ...]:
        return self.joints[len(self.arm_joints):]

    def __post_init__(self):
        if self.joints[: len(self.arm_joints)] != self.arm_joints:
            raise ValueError(f"{self.name}: arm_joints must be the leading entries of joints")
        if len(self.tips) != 5 or len(self.middles) != 5:
            raise ValueError(f"{self.name}: need 5 tips and 5 middles (thumb..little)")
        if len(self.palm_frame_links) != len(HUMAN_PALM_FRAME):
            raise ValueError(f"{self.name}: palm_frame_links needs {len(HUMAN_PALM_FRAME)} links")
        if len(self.keypoint_links) != 21:
            raise ValueError(f"{self.name}: keypoint_links needs 21 links (OpenPose order)")
        for table in (self.keypoint_chains, self.mano_projection):
            for joint, _ in table:
                if joint not in self.hand_joints:
                    raise ValueError(f"{self.name}: {joint!r} is not a hand joint")


_FINGERS = ("FF", "MF", "RF", "LF")
_FINGER_MCP = {"FF": 5, "MF": 9, "RF": 13, "LF": 17}

_ADROIT_CHAINS: list[tuple[str, tuple[int, int, int]]] = []
for _f in _FINGERS:
    _m = _FINGER_MCP[_f]
    _ADROIT_CHAINS += [
        (f"{_f}J3", (0, _m, _m + 1)),  # abduction: metacarpal vs proximal phalanx
        (f"{_f}J2", (0, _m, _m + 1)),  # MCP flexion
        (f"{_f}J1", (_m, _m + 1, _m + 2)),  # PIP flexion
        (f"{_f}J0", (_m + 1, _m + 2, _m + 3)),  # DIP flexion
    ]
_ADROIT_CHAINS += [
    ("THJ4", (0, 1, 2)),
    ("THJ3", (0, 1, 2)),
    ("THJ2", (1, 2, 3)),
    ("THJ1", (1, 2, 3)),
    ("THJ0", (2, 3, 4)),
]

_S2 = 0.707
# DexMV SIM misc/joint_utils.py (dexmv_reference.md section 2.2), MANO frames: 0 wrist, then
# thumb, index, middle, ring, little, 3 frames each.
_ADROIT_MANO = (
    ("THJ4", (1, (_S2, 0.0, -_S2))),
    ("THJ3", (1, (_S2, 0.0, _S2))),
    ("THJ2", (2, (_S2, 0.0, _S2))),
    ("THJ1", (2, (0.0, 1.0, 0.0))),
    ("THJ0", (3, (0.0, 1.0, 0.0))),
    ("FFJ3", (4, (0.0, 1.0, 0.0))),
    ("FFJ2", (4, (0.0, 0.0, 1.0))),
    ("FFJ1", (5, (0.0, 0.0, 1.0))),
    ("FFJ0", (6, (0.0, 0.0, 1.0))),
    ("MFJ3", (7, (0.0, 1.0, 0.0))),
    ("MFJ2", (7, (-0.173, 0.0, 0.984))),
    ("MFJ1", (8, (-0.173, 0.0, 0.984))),
    ("MFJ0", (9, (-0.173, 0.0, 0.984))),
    ("RFJ3", (10, (0.0, 1.0, 0.0))),
    ("RFJ2", (10, (-0.342, 0.0, 0.939))),
    ("RFJ1", (11, (-0.342, 0.0, 0.939))),
    ("RFJ0", (12, (-0.342, 0.0, 0.939))),
    ("LFJ4", (13, (-0.984, 0.0, 0.173))),
    ("LFJ3", (13, (0.0, 1.0, 0.0))),
    ("LFJ2", (13, (-0.642, 0.0, 0.766))),
    ("LFJ1", (14, (-0.642, 0.0, 0.766))),
    ("LFJ0", (15, (-0.642, 0.0, 0.766))),
)

ADROIT = RobotSpec(
    name="adroit",
    joints=(
        "ARTx", "ARTy", "ARTz", "ARRx", "ARRy", "ARRz", "WRJ1", "WRJ0",
        "FFJ3", "FFJ2", "FFJ1", "FFJ0", "MFJ3", "MFJ2", "MFJ1", "MFJ0",
        "RFJ3", "RFJ2", "RFJ1", "RFJ0", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
        "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
    ),
    arm_joints=("ARTx", "ARTy", "ARTz", "ARRx", "ARRy", "ARRz"),
    palm="palm",
    tips=tuple(Link(f"S_{f}tip", "site") for f in ("th", "ff", "mf", "rf", "lf")),
    middles=tuple(Link(f"{f}middle") for f in ("th", "ff", "mf", "rf", "lf")),
    palm_frame_links=(Link("palm"), Link("ffknuckle"), Link("mfknuckle"), Link("rfknuckle")),
    keypoint_links=(
        (Link("palm"), Link("thbase"), Link("thmiddle"), Link("thdistal"), Link("S_thtip", "site"))
        + tuple(
            l
            for f in ("ff", "mf", "rf", "lf")
            for l in (Link(f"{f}knuckle"), Link(f"{f}middle"), Link(f"{f}distal"), Link(f"S_{f}tip", "site"))
        )
    ),
    grasp_site="S_grasp",
    keypoint_chains=tuple(_ADROIT_CHAINS),
    mano_projection=_ADROIT_MANO,
)

ROBOTS = {"adroit": ADROIT}


def get_robot(name: str) -> RobotSpec:
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; valid robots: {sorted(ROBOTS)}")
    return ROBOTS[name]


def gymnasium_adroit_model():
    """The gymnasium-robotics Adroit relocate model, ready for MJX (noslip off).

    The retargeting tests and benchmarks use it directly; the project's envs build their own
    scenes with the same first 30 joints.
    """
    import os

    import gymnasium_robotics
    import mujoco

    path = os.path.join(os.path.dirname(gymnasium_robotics.__file__), "envs/assets/adroit_hand/adroit_relocate.xml")
    model = mujoco.MjModel.from_xml_path(path)
    model.opt.noslip_iterations = 0  # MJX has no noslip solver
    return model
