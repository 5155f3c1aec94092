"""Human demos -> robot demos for a task env (DexMV's demonstration translation).

::

    python -m experiments.translate --task relocate --obj mug --source synthetic --out mug.npz
    python -m experiments.translate --task relocate --obj mustard_bottle \\
        --source ../shared/data/dexmv_relocate_mustard_example --out mustard_real.npz
    python -m experiments.translate --task relocate --obj mug --source synthetic --num 20 \\
        --objective fingertip retarget.alpha=0 --out ablation.npz

Pipeline: human demos (synthetic generator, or a DexMV-format directory, cleaned and brought into
the table frame; gaps filled, hand and object low-pass filtered) -> object-aware grasp
stabilisation (the object rests at one pose on the table until it is picked up, the hand is rigid on it
while held) -> TSV retargeting (batched Gauss-Newton) -> fingertip snap (the robot hand is
~1.2x the human one: fingertips in contact are moved onto the object's collision surface, the
others kept off it, and the palm and phalanges pushed out of the object and the table; over
the hold the snapped hand is carried rigidly with the object by the arm and the wrist) ->
minimum-jerk spline at 100 Hz -> inverse dynamics -> contact torques (fingertip grip forces
and the held object's weight, the terms inverse dynamics without constraints cannot know) ->
normalised actions -> a PI-tracked replay in the env (the arm damped) whose applied
controls become the actions (``retarget.tracking``: the open-loop replay then reproduces the
tracked motion exactly; ``track.enabled=false`` keeps the inverse-dynamics actions; each demo
is tracked with ``track.retries`` too and keeps the replay that tracks its fingers best
without losing the first gain set's lift or success, :func:`track_with_retries`). Object
poses are interpolated to 100 Hz; the relocate target is the hindsight goal (last object
position). ``grasp.*`` settings switch the object-aware steps off (``grasp.stabilize=false
grasp.snap=false grasp.grip_force=0 grasp.carry_weight=false track.enabled=false`` is the plain
DexMV-style translation); ``synth_grasp=side`` grips the synthetic bottle and box from the
side, as DexMV's real mustard demo does, instead of from the top. Observations and rewards
are the env's own, computed on the demo states: by default the reference motion (DexMV's:
the retargeted robot joints, the object on its measured path); ``states=replay`` takes the
tracked replay's simulated states instead, the ones the actions reproduce open loop, so every
(observation, action) pair is one the env can produce. ``start=env`` fades the robot in from the env's reset pose over the first
``start_blend`` seconds of the kept steps (episodes start there; the human hand starts
anywhere), and ``keep=lifted|success`` keeps only the demos whose open-loop replay lifts the
object by 2 cm or ends in the env's success; the summary reports how many of how many were
kept, and the gates are measured on all of them against the reference motion.

Tasks (:data:`TASK_RULES`): relocate (any of the five objects; target = hindsight goal), pour
(the mug; the demo is shifted so that the mug ends above the env's tank, the pouring site is
the mug's last position, and the water, which video does not see, starts in the mug and
follows the tracked replay's physics) and place inside (the banana; shifted so that it ends
over the static mug; the hold ends when the banana comes to rest, so the grasp terms fade out
at the release). Demos longer than the env horizon keep their last ``horizon``
control steps (the grasp and carry; the hand's approach from rest is what gets cut).

The summary reports the mean TSV residual (mm, unweighted mean distance between scaled human
and robot TSVs), joint-limit hits, clipped actions, and open-loop replay of the actions in the
env (finger-joint RMSE, arm position error, lift rate), plus the hold-phase fingertip contact
check against the object's collision geometry.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import os
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

DATASET_VERSION = 1


@dataclasses.dataclass(frozen=True)
class GraspConfig:
    """Object-aware steps of the translation (see :func:`translate`).

    Attributes:
      stabilize: before the hold, keep the object at its mean rest pose; while it is held,
        replace the hand keypoints by their mean in the object frame (mapped by each frame's
        object pose): a held object moves rigidly with the hand, so this averages the
        hand-pose noise over the hold.
      settle: with ``stabilize``, put that rest pose onto the table (:func:`table_rest`): the
        measured one is a few mm inside or above it.
      settle_tilt_deg: the rest pose's tilt is also removed when it is within this of the
        model's rest orientation (a larger tilt is kept: the object rests on another face).
        The hold keeps the measured poses, so levelling the rest pose moves a long object's
        ends against the grasp: 100 demos, 10 deg against 0 (the height alone): large clamp
        replay lift 46 against 52 %, finger RMSE 0.070 against 0.065; mug 63 against 54 %;
        sugar box 9 % both (BENCHMARKS.md).
      hold_threshold: object displacement from its rest (m) that marks it as held (the last
        crossing before it has surely moved, see :func:`held_weights`).
      hold_confirm: displacement from its start (m) at which the object has surely been picked
        up (above the pose noise, below the smallest lift).
      ramp_frames: video frames before the hold over which the object-aware terms fade in.
      hold_temporal: with ``stabilize``, keep the retargeting's temporal term on held frames
        too. Off (the default), its weight is ``alpha * (1 - held)``: the stabilised keypoints
        of a held object carry no jitter for the term to remove, and with it the hand lagged
        behind the grasp by about 20 video frames (a sugar-box demo: the index fingertip
        moved from 11 mm inside the box to 8 mm outside it over the first 0.7 s of the hold,
        while the grasp snap's one correction fits the converged pose of the middle frame).
      snap: move the robot fingertips in contact onto the object surface (hand joints only,
        Gauss-Newton on the object's collision primitives at the middle held frame).
      rigid_hold: with ``snap``, keep the snapped hand rigid on the object over the hold: every
        fully held frame takes the snapped middle frame's finger joints, and the arm and wrist
        joints are solved so that the palm keeps its pose relative to the object
        (:func:`hold_arm`); the ramps blend into it by their hold weight. The stabilised human
        hand is rigid on the object there, but the per-frame retargeting drifts: on a clamp
        demo the palm moved about 1 cm against the clamp within two video frames, which put a
        fingertip 8 mm inside it where the middle frame's fingertips touched it.
      rigid_weight: with ``rigid_hold``, the share of the rigid pose a fully held frame takes
        (1: all of it; below 1 the rest is the per-frame retargeted pose, so the held hand
        keeps part of its motion against the object).
      contact_reach: a finger is in contact when its human fingertip is within this of the
        surface (m); the thumb and at least ``min_contacts`` fingers always are.
      min_contacts: fewest fingers in contact, thumb included.
      tip_gap: target gap (m) between the pad of a fingertip in contact (its distal collision
        capsule) and the surface. The snap measures the tip sites, which sit on the capsules'
        axes a radius inside the pad (7.05 mm, the thumb 9.18 mm), so a site's target distance
        is its capsule's radius plus this. (A single 7 mm target for every site put the thumb
        2 mm inside by design, against the penetration bound.)
      clear_offset: smallest signed distance of the other fingertips (m).
      clear_hand: also push every other hand geom (palm, phalanges) out of the object and the
        table, using MuJoCo's own collision detection on the env's geoms: a reference pose
        that penetrates cannot be reached by the simulated hand, so it would only show up as
        tracking error and as contact forces the actions did not plan for.
      penetration_tol: penetration (m) a hand geom may keep with ``clear_hand``.
      penetration_scale: the penetration residuals' scale against the fingertip targets' (the
        cost weighs it squared). At 1 the joint regularisation could hold a finger inside
        the object: a little finger retargeted fully curled 10 mm into a mustard bottle was
        left 8 mm inside, where taking it out moves its joints by about 1 rad in all; at 3 it
        ends 1.3 mm inside (10 bottle demos: deepest fingertip 8.8 -> 3.9 mm).
      clear_self: with ``clear_hand``, also part hand geoms that penetrate each other (the
        human fingers retargeted onto the larger robot hand overlap, mostly ring and little).
      snap_iters: Levenberg-Marquardt iterations per frame of the clearing before the hold.
      clear_passes: passes of that clearing (each solves the frames still penetrating after
        the previous pass's smoothing).
      clear_exact_passes: passes after those whose corrections are not smoothed. Smoothing
        keeps a fifth of an isolated frame's correction, so a lone frame the retargeting put
        deep inside the object is only partly cleared by the smoothed passes (the clamp's 8
        worst-tracked demos: 47 video frames left 3-16 mm inside; after one exact pass 3, the
        deepest 10 mm, where the solve from that start ends in a local minimum); a reference
        through the object cannot be tracked, and a simulated finger that meets the object
        there can be caught on its wrong side for the rest of the demo (100 clamp demos:
        finger RMSE 0.050 -> 0.049 rad; BENCHMARKS.md, "validation gates").
      approach_margin: with ``clear_hand``, outside the hold and its ramps the hand geoms
        other than the fingertips keep this distance (m) from everything that is not the hand
        (the resting object, the table, a static mug): the replayed arm tracks its reference
        to about 8 mm, and a palm that reaches a standing box before the fingers have closed
        pushes it over (0: they may touch, penetrating by at most ``penetration_tol``). 8 mm,
        that tracking error, against 5 mm (100 demos per object): finger RMSE clamp 0.051 ->
        0.044 rad (a thumb phalanx of the replayed hand caught on the resting clamp and held
        the thumb 0.3-0.8 rad off its grip), can 0.048 -> 0.040, mug 0.042 -> 0.038; replay
        lift mug 71 -> 67 %, can 61 -> 57 %, clamp 51 -> 55 %; 10 mm: clamp 0.050.
      ramp_margin: with ``clear_hand``, the margin (m, at most ``approach_margin``) the finger
        geoms keep from the object (the fingertips' distal geoms excepted) and the table in the
        ramps of the hold, fading linearly from this where the hold weight is 0 to none where
        it is 1; the palm keeps none there. 0, the default: no margin in the ramps. A finger
        whose reference closes onto the object along its surface is caught on it in the
        replay (a clamp demo: the thumb's phalanges met the clamp at the ramp's start and
        held THJ4 0.8 rad off its grip for the rest of the hold). 8 mm against 0, 100 demos
        (seed 0): clamp finger RMSE 0.049 -> 0.043 rad with replay lift 64 -> 58 %, but the
        sugar box's lift 54 -> 47 %, under its 50 % target (BENCHMARKS.md, "validation gates").
      grasp_iters: Levenberg-Marquardt iterations of the grasp snap (one frame per demo, so it
        can afford to converge: the contacts with the object make it the slower problem).
      close_path: with ``snap``, a finger not in contact whose grip can only be reached
        through the object stops where it first comes within ``clear_offset`` of it. Its
        joints are moved on the straight path from their pose before the hold (or from open,
        if that pose is inside) to the grip, with the rest of the hand at the grip. The
        simulated finger is stopped by the object on that way, so a reference past it is only
        tracking error, and the contact it makes pushes the object in the hand. A human
        finger curled around a thin clamp handle, retargeted onto the longer robot finger,
        passes through the handle (100 clamp demos: the little finger's joints up to 1.5 rad
        short of their reference through the hold; finger RMSE 0.060 -> 0.051 rad).
      snap_workers: processes the snap's demos are split over (0: one per CPU; the snap is
        per-frame Levenberg-Marquardt in MuJoCo C and numpy, one core per process). They are
        spawned, so a script that translates 16 or more demos needs the usual
        ``if __name__ == "__main__":`` guard; 1 keeps the snap in the calling process.
      slide_weight: regularisation of the hand translation in the snap (per m^2, against the
        squared fingertip distances).
      joint_weight: regularisation of the hand joints in the snap (per rad^2): how far the
        snapped pose may move from the retargeted one (1e-4: 0.1 rad costs as much as 1 mm).
      grip_force: normal force (N) each fingertip in contact presses onto the object with;
        its joint torques ``J^T f`` are added to the actions (the contact term DexMV drops).
      balance_grip: scale the fingertip forces so that they add up to as little net force and
        torque on the object as their normals allow (:func:`balanced_grip`); off: ``grip_force``
        on every fingertip in contact.
      carry_weight: add the held object's weight to the arm and wrist torques.
    """

    stabilize: bool = True
    settle: bool = True
    settle_tilt_deg: float = 10.0
    hold_threshold: float = 0.015
    hold_confirm: float = 0.04
    ramp_frames: int = 6
    hold_temporal: bool = False
    snap: bool = True
    rigid_hold: bool = True
    rigid_weight: float = 1.0
    contact_reach: float = 0.03
    min_contacts: int = 3
    tip_gap: float = 0.0
    clear_offset: float = 0.005
    clear_hand: bool = True
    penetration_tol: float = 0.001
    penetration_scale: float = 3.0
    clear_self: bool = True
    snap_iters: int = 20
    clear_passes: int = 3
    clear_exact_passes: int = 1
    approach_margin: float = 0.008
    ramp_margin: float = 0.0
    grasp_iters: int = 100
    close_path: bool = True
    snap_workers: int = 0
    slide_weight: float = 0.1
    joint_weight: float = 1e-4
    grip_force: float = 10.0
    balance_grip: bool = True
    carry_weight: bool = True

    def __post_init__(self):
        if not 0.0 <= self.rigid_weight <= 1.0:
            raise ValueError(f"grasp.rigid_weight must be within [0, 1], got {self.rigid_weight}")
        if not 0.0 <= self.ramp_margin <= self.approach_margin:
            raise ValueError(f"grasp.ramp_margin must be within [0, grasp.approach_margin="
                             f"{self.approach_margin}], got {self.ramp_margin}")


@dataclasses.dataclass(frozen=True)
class TaskRules:
    """What the translation needs to know of a task.

    Attributes:
      objects: the human-demo objects of the task (the first is the default).
      object_joint, object_body: the manipulated object's free joint and body in the env.
      release: the hand lets go of the object before the end (place): the held weights fall
        back to 0 once the object has come to rest at its final pose.
      align: frame alignment of the demo: ``None`` (the demo is in the env's table frame), or
        a horizontal shift that puts the object's last position onto the env's pouring site
        (``"site"``, DexMV's pour: it moves the tank to the demo instead; here the tank is
        part of the model) or onto the static mug (``"mug"``, place inside).
      target: the episode's mocap marker: ``"last_object"`` (the hindsight goal: relocate's
        target, pour's pouring site) or ``"env"`` (the env's own: the place mug is fixed).
      synth_speed: pace of the synthetic demos (1 = human-like). Pour and place run at 1.6x so
        that most of the task (about 4-7 s at a human pace) fits DexMV's 200-step horizon (at
        2x and faster the arm can no longer follow).
    """

    objects: tuple[str, ...]
    object_joint: str
    object_body: str
    release: bool = False
    align: str | None = None
    target: str = "last_object"
    synth_speed: float = 1.0

    def env_name(self, task: str, obj: str) -> str:
        return f"{task}-{obj}" if task == "relocate" else task


def _relocate_objects() -> tuple[str, ...]:
    from envs import RELOCATE_OBJECTS

    return tuple(RELOCATE_OBJECTS)


TASK_RULES = {
    "relocate": TaskRules(_relocate_objects(), "object_joint", "object"),
    "pour": TaskRules(("mug",), "mug_joint", "mug", align="site", synth_speed=1.6),
    "place_inside": TaskRules(("banana",), "banana_joint", "banana", release=True, align="mug",
                              target="env", synth_speed=1.6),
}


def task_rules(task: str, obj: str | None = None) -> tuple[TaskRules, str]:
    """``(rules, object)`` of a task; ``obj`` None or empty picks the task's object."""
    if task not in TASK_RULES:
        raise ValueError(f"unknown task {task!r}; valid: {sorted(TASK_RULES)}")
    rules = TASK_RULES[task]
    if not obj and len(rules.objects) > 1:
        raise ValueError(f"{task} needs an object: one of {list(rules.objects)}")
    obj = obj or rules.objects[0]
    if obj not in rules.objects:
        raise ValueError(f"{task} demos use one of {list(rules.objects)}, got object {obj!r}")
    return rules, obj


@dataclasses.dataclass(frozen=True)
class TranslateConfig:
    """Translation settings (retargeting, actions, object-aware steps and the horizon rule)."""

    retarget: Any = None  # retarget.config.RetargetConfig (filled by default_config)
    horizon_rule: str = "tail"  # "tail": keep the last horizon steps; "head": the first
    skip_first: int = 10  # DexMV: the first frames of real captures are badly estimated
    smooth: bool = True  # low-pass filter hand and object (clean.smooth defaults) before retargeting
    grasp: GraspConfig = GraspConfig()
    track: Any = None  # retarget.tracking.TrackConfig (filled by default_config)
    synth_speed: float = 0.0  # pace of synthetic demos; 0 = the task's (TaskRules.synth_speed)
    # how synthetic demos grip the object: "top", or "side" (the bottle and the box only;
    # dexmv_jax.human.synthetic.GRASPS)
    synth_grasp: str = "top"
    # "demo": the robot starts at the first retargeted pose; "env": at the env's reset pose,
    # blended into the demo over ``start_blend`` seconds (:func:`blend_start`)
    start: str = "demo"
    start_blend: float = 0.8
    # the dataset's states: "reference" (the retargeted motion with the object on its measured
    # path, as DexMV) or "replay" (the tracked replay's simulated states, those the actions
    # reproduce open loop)
    states: str = "reference"
    # which demos the dataset keeps: "all", or those whose open-loop replay "lifted" the
    # object by >= 2 cm or ended in the env's "success"
    keep: str = "all"

    def __post_init__(self):
        from dexmv_jax.human import synthetic

        check_demo_choices(self)
        synthetic.check_grasp(self.synth_grasp, "synth_grasp")
        if self.start_blend <= 0:
            raise ValueError(f"start_blend must be > 0 seconds, got {self.start_blend}")


START_RULES = ("demo", "env")
STATE_SOURCES = ("reference", "replay")
KEEP_RULES = ("all", "lifted", "success")


def check_demo_choices(cfg, prefix: str = "") -> None:
    """Raises ValueError naming the valid values if ``cfg.start``, ``cfg.states`` or ``cfg.keep``
    is not one of them (``prefix``: the settings' place in the caller's config, e.g. ``"demos."``)."""
    for name, valid in (("start", START_RULES), ("states", STATE_SOURCES), ("keep", KEEP_RULES)):
        if getattr(cfg, name) not in valid:
            raise ValueError(f"unknown {prefix}{name}={getattr(cfg, name)!r}; valid: {list(valid)}")


def default_config(objective: str = "vector") -> TranslateConfig:
    from retarget import config as rcfg
    from retarget import tracking

    return TranslateConfig(retarget=dataclasses.replace(rcfg.default_config(), objective=objective),
                           track=tracking.TrackConfig())


# ----------------------------------------------------------------------------- human side


def human_demos(task: str, obj: str, source: str, num: int, noise: str, seed: int, speed: float = 1.0,
                grasp: str = "top"):
    """``HumanDemo`` batch in the table frame from the generator (at pace ``speed``, gripping
    with ``grasp``) or a DexMV directory."""
    from dexmv_jax import human
    from dexmv_jax.human import synthetic

    if source == "synthetic":
        cfg = dataclasses.replace(synthetic.default_config(), speed=speed, grasp=grasp)
        return human.generate(task, obj, num, jax.random.PRNGKey(seed), noise=noise, cfg=cfg)
    path = Path(source)
    if not path.is_dir():
        raise FileNotFoundError(
            f"demo source {source!r} is neither 'synthetic', a robot-demo .npz, nor a directory")
    demo = human.load_dexmv_dir(path)
    if demo.object_name != obj:
        raise ValueError(f"{path} holds a {demo.object_name!r} demo, not {obj!r}")
    return human.stack([demo])


def _interp_object(object_pose: np.ndarray, fps: float, t: np.ndarray) -> np.ndarray:
    """``[T, 4, 4]`` poses at ``fps`` -> ``[M, 7]`` (pos, wxyz quat) at times ``t`` (lerp/slerp)."""
    from scipy.spatial.transform import Rotation, Slerp

    T = object_pose.shape[0]
    times = np.arange(T) / fps
    t = np.clip(t, 0, times[-1])
    pos = np.stack([np.interp(t, times, object_pose[:, :3, 3][:, k]) for k in range(3)], -1)
    rot = Slerp(times, Rotation.from_matrix(object_pose[:, :3, :3]))(t)
    quat = rot.as_quat()[:, [3, 0, 1, 2]]
    return np.concatenate([pos, quat], -1)


# ----------------------------------------------------------------------------- object-aware steps


def held_weights(object_pose: np.ndarray, mask: np.ndarray, threshold: float, ramp: int,
                 release: bool = False, confirm: float = 0.04) -> np.ndarray:
    """``[N, T]`` in [0, 1]: 1 while the object is held, ramping up over ``ramp`` frames before.

    The hold starts where the object leaves its rest for good: the first frame where it is
    more than ``confirm`` from its start (mean of the first 3 valid frames) is surely moving;
    the rest position is the median of the frames before it, and the hold begins after the
    last frame before that within ``threshold`` of the rest. A pose estimate's drift (1-2 cm
    over a second in the synthetic post-processing noise) crosses ``threshold`` on its own:
    the first crossing marked a third of the synthetic demos as held up to 2 s before the
    grasp. The hold lasts to the end of the demo (relocate and pour never let go). With
    ``release`` it ends where the object comes to rest for good (every later frame within
    ``threshold`` of its last position), ramping down over the ``ramp`` frames after.
    """
    N, T = mask.shape
    w = np.zeros((N, T), np.float32)
    for i in range(N):
        valid = np.flatnonzero(mask[i] > 0)
        p = object_pose[i, :, :3, 3]
        sure = valid[np.linalg.norm(p[valid] - p[valid[:3]].mean(0), axis=-1) > confirm]
        if sure.size == 0:
            continue
        before = valid[valid < sure[0]]
        if before.size == 0:
            on = int(sure[0])
        else:
            rest = np.median(p[before], axis=0)
            still = before[np.linalg.norm(p[before] - rest, axis=-1) <= threshold]
            on = int(still[-1]) + 1 if still.size else int(before[0])
        w[i, on:] = 1.0
        for k in range(1, ramp + 1):
            if on - k >= 0:
                w[i, on - k] = 1.0 - k / (ramp + 1)
        if release:
            away = valid[np.linalg.norm(p[valid] - p[valid[-1]], axis=-1) > threshold]
            off = int(away[-1]) + 1 if away.size else on
            off = max(off, on + 1)
            w[i, off:] = 0.0
            for k in range(ramp):
                if off + k < T:
                    w[i, off + k] = 1.0 - (k + 1) / (ramp + 1)
        w[i] *= mask[i] > 0
    return w


def rest_object(object_pose: np.ndarray, held: np.ndarray, mask: np.ndarray | None = None,
                release: bool = False, settle=None) -> np.ndarray:
    """Object poses ``[N, T, 4, 4]`` with one rest pose before the object is picked up.

    Until the hold, the object stands still: its measured poses are replaced by their mean
    (rotation re-orthonormalised), so the noise does not make it jitter or hover on the table;
    over the ramp frames the pose blends into the measured one (positions linearly, rotation
    switching halfway). ``settle`` (``[4, 4] -> [4, 4]``, e.g. :func:`table_rest`) maps that
    first rest pose onto a physical one. With ``release`` the valid frames after the hold
    (``mask [N, T]``) rest at their mean pose the same way.
    """
    out = object_pose.copy()
    T = object_pose.shape[1]
    valid = np.ones(held.shape, bool) if mask is None else mask > 0

    def mean_pose(i, frames):
        u, _, vt = np.linalg.svd(object_pose[i, frames, :3, :3].mean(0))
        rest = np.eye(4, dtype=object_pose.dtype)
        rest[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
        rest[:3, 3] = object_pose[i, frames, :3, 3].mean(0)
        return rest

    for i in range(object_pose.shape[0]):
        on = np.flatnonzero(held[i] > 0)
        if on.size == 0:
            continue
        full = np.flatnonzero(held[i] >= 1.0)
        first_full = full[0] if full.size else on[-1] + 1
        last_full = full[-1] if full.size else on[0] - 1
        segments = [(np.arange(on[0]), on[on < first_full])]
        if release:
            after = np.arange(on[-1] + 1, T)
            segments.append((after[valid[i, after]], on[on > last_full]))
        for k, (frames, ramp) in enumerate(segments):
            if frames.size == 0:
                continue
            rest = mean_pose(i, frames)
            if k == 0 and settle is not None:
                rest = settle(rest)
            out[i, frames] = rest
            for t in ramp:
                w = held[i, t]
                out[i, t, :3, 3] = (1.0 - w) * rest[:3, 3] + w * object_pose[i, t, :3, 3]
                if w < 0.5:
                    out[i, t, :3, :3] = rest[:3, :3]
    return out


def table_rest(m, object_joint: str, max_tilt_deg: float):
    """A map of a measured rest pose ``[4, 4]`` onto the table: ``settle(pose) -> pose``.

    The pose estimate of an object standing on the table is off by a few mm and degrees
    (sugar box, 2 cameras + post-processing: 4.7 mm inside the table to 9.8 mm above it, tilts
    up to 6 deg), and a simulated object started there pops out of the table or rocks, which
    topples the tall ones before the hand arrives. Within ``max_tilt_deg`` of the model's rest
    orientation (``qpos0``, DexMV's YCB orientation) the tilt is removed and the yaw about z
    kept (0 keeps the measured rotation); the height then puts the object's collision geoms
    onto the ``table_top`` geom (MuJoCo's geom distance).
    """
    import mujoco
    from scipy.spatial.transform import Rotation

    adr = m.jnt_qposadr[m.joint(object_joint).id]
    body = m.jnt_bodyid[m.joint(object_joint).id]
    upright = Rotation.from_quat(np.asarray(m.qpos0[adr + 3:adr + 7])[[1, 2, 3, 0]]).as_matrix()
    table = m.geom("table_top").id
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body and (m.geom_contype[g] or m.geom_conaffinity[g])]
    d = mujoco.MjData(m)
    lift = 0.5  # measured from above the table, where every geom is clear of it

    def settle(pose: np.ndarray) -> np.ndarray:
        out = pose.copy()
        M = upright @ pose[:3, :3].T
        yaw = np.arctan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])
        level = Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix() @ upright
        tilt = np.degrees(np.arccos(np.clip((np.trace(level.T @ pose[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
        if tilt <= max_tilt_deg:
            out[:3, :3] = level
        probe = out.copy()
        probe[2, 3] = lift
        _set_object(m, d, probe, object_joint)
        mujoco.mj_kinematics(m, d)
        gap = min(mujoco.mj_geomDistance(m, d, g, table, 2 * lift, None) for g in geoms)
        out[2, 3] = lift - gap
        return out

    return settle


def stabilize_grasp(kp: np.ndarray, object_pose: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Keypoints ``[N, T, 21, 3]`` with the held frames' hand rigid in the object frame.

    The hand's object-frame keypoints are averaged over the fully held frames and mapped back
    with each frame's object pose; ramp frames blend the measured and the rigid hand.
    """
    out = kp.copy()
    for i in range(kp.shape[0]):
        full = held[i] >= 1.0
        if not full.any():
            continue
        R, p = object_pose[i, :, :3, :3], object_pose[i, :, :3, 3]
        local = np.einsum("tji,tkj->tki", R, kp[i] - p[:, None])  # R^T (x - p)
        mean = local[full].mean(0)
        rigid = np.einsum("tij,kj->tki", R, mean) + p[:, None]
        w = held[i][:, None, None]
        out[i] = np.where(w > 0, (1.0 - w) * kp[i] + w * rigid, kp[i])
    return out


def _collision_primitives(env, obj: str):
    """The object's surface model of the object-aware steps: the env's collision primitives.

    They are the collision geometry of the default ``collision="primitives"`` envs; with
    ``collision="hull"`` they are a close fit of the same mesh (``envs.objects``).
    """
    from envs import objects

    return objects.collision_primitives(obj, scale=env.unwrapped.cfg.object_scale)


def _sdf_and_normal(points: np.ndarray, prims, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``[K]`` and outward unit normal ``[K, 3]`` (object frame, central differences)."""
    from envs import objects

    # the points and their 6 offsets in one call: the clearing calls this for 5 points at a
    # time, where each call's overhead outweighs its arithmetic
    offsets = np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)]) * eps
    sdf = objects.primitive_sdf((points[:, None] + offsets[None]).reshape(-1, 3), prims).reshape(-1, 7)
    n = (sdf[:, 1:4] - sdf[:, 4:]) / (2 * eps)
    return sdf[:, 0], n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)


def grasp_contacts(m, kp: np.ndarray, object_pose: np.ndarray, held: np.ndarray, prims, gc) -> np.ndarray:
    """``[N, 5]`` bool: fingers (thumb..little) whose human fingertip touches the held object.

    A finger touches when its fingertip is within ``contact_reach`` of the surface on average
    over the fully held frames; the thumb always does, and the nearest fingers are added up to
    ``min_contacts``. Demos that never hold the object have no contacts.
    """
    from retarget.robots import HUMAN_TIPS

    N = kp.shape[0]
    out = np.zeros((N, 5), bool)
    for i in range(N):
        full = np.flatnonzero(held[i] >= 1.0)
        if full.size == 0:
            continue
        R, p = object_pose[i, full, :3, :3], object_pose[i, full, :3, 3]
        tips = np.einsum("tji,tkj->tki", R, kp[i, full][:, list(HUMAN_TIPS)] - p[:, None])
        d = np.array([_sdf_and_normal(tips[:, f], prims)[0].mean() for f in range(5)])
        c = d < gc.contact_reach
        c[0] = True
        order = np.argsort(np.where(c, -np.inf, d))
        c[order[: max(gc.min_contacts, 1)]] = True
        out[i] = c
    return out


def _set_object(m, d, pose: np.ndarray, joint: str) -> None:
    import mujoco

    adr = m.jnt_qposadr[m.joint(joint).id]
    d.qpos[adr:adr + 3] = pose[:3, 3]
    quat = np.zeros(4)
    # MuJoCo's conversion (w first): scipy's took a third of a clearing solve's set-up
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3], np.float64).ravel())
    d.qpos[adr + 3:adr + 7] = quat


def _collides(m) -> np.ndarray:
    """``[ngeom]`` which geoms take part in collisions."""
    return (m.geom_contype | m.geom_conaffinity) != 0


def fingertip_geoms(m) -> list[np.ndarray]:
    """The collision geom ids of each fingertip's body, in ``scene.FINGERTIP_SITES`` order."""
    from envs import scene

    collides = _collides(m)
    return [np.flatnonzero((m.geom_bodyid == m.site_bodyid[m.site(s).id]) & collides)
            for s in scene.FINGERTIP_SITES]


def _palm_carriers(m, robot) -> int:
    """How many of ``robot.joints`` carry its palm (the arm and the wrist); they must lead."""
    chain, b = set(), m.body(robot.palm).id
    while b:
        chain.add(b)
        b = m.body_parentid[b]
    carries = [m.jnt_bodyid[m.joint(j).id] in chain for j in robot.joints]
    n = sum(carries)
    if not all(carries[:n]):
        raise ValueError(f"{robot.name}: the joints that carry the palm must lead its joints")
    return n


def hold_arm(m, q_grip: np.ndarray, pose_grip: np.ndarray, poses: np.ndarray, q_init: np.ndarray,
             joints, palm: str, lever: float = 0.1, iters: int = 30, tol: float = 1e-6) -> np.ndarray:
    """Joints ``[K, A]`` that carry the palm of ``q_grip`` rigidly with the object.

    ``q_grip [30]`` grips the object at its pose ``pose_grip [4, 4]``; for each object pose of
    ``poses [K, 4, 4]`` the palm's target is the same pose relative to the object.
    Levenberg-Marquardt on the palm's position error (m) and orientation error (rotation
    vector times ``lever``, m: 0.1 rad costs as much as 1 cm, about what it moves the
    fingertips) over the ``A`` joints named ``joints`` (the others keep ``q_grip``'s values),
    from ``q_init [K, A]`` and regularised weakly towards it (the arm and the wrist together
    are redundant), inside the joints' ranges, until every error is below ``tol`` (m: 1 um).
    A target beyond the ranges is reached as closely as they allow. The wrist is among the
    joints because the arm alone often cannot: its forward slide ends at 0.2 m, and with the
    wrist fixed it stopped the exact palm pose short in 7 of 10 clamp demos (the palm up to
    83 mm off).
    """
    import mujoco

    d = mujoco.MjData(m)
    body = m.body(palm).id
    ids = [m.joint(j).id for j in joints]
    qadr, dadr = m.jnt_qposadr[ids], m.jnt_dofadr[ids]
    lo, hi = m.jnt_range[ids].T
    d.qpos[:q_grip.size] = q_grip
    mujoco.mj_kinematics(m, d)
    rel_R = pose_grip[:3, :3].T @ d.xmat[body].reshape(3, 3)
    rel_p = pose_grip[:3, :3].T @ (d.xpos[body] - pose_grip[:3, 3])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    reg = 1e-6 * np.eye(len(ids))

    quat, rot = np.zeros(4), np.zeros(3)

    def error(z, R_t, p_t):
        d.qpos[qadr] = z
        mujoco.mj_kinematics(m, d)
        # the rotation vector by MuJoCo's own log map (scipy's took 60 % of the solve)
        mujoco.mju_mat2Quat(quat, (R_t @ d.xmat[body].reshape(3, 3).T).ravel())
        mujoco.mju_quat2Vel(rot, quat, 1.0)
        return np.concatenate([p_t - d.xpos[body], lever * rot])

    out = np.empty((len(poses), len(ids)))
    for k, (pose, z0) in enumerate(zip(poses, q_init)):
        R_t, p_t = pose[:3, :3] @ rel_R, pose[:3, :3] @ rel_p + pose[:3, 3]
        z = np.clip(np.array(z0, np.float64), lo, hi)
        e = error(z, R_t, p_t)
        cost, lam = e @ e + (z - z0) @ reg @ (z - z0), 1e-3
        for _ in range(iters):
            if np.abs(e).max() < tol:
                break
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacBody(m, d, jacp, jacr, body)
            J = np.concatenate([jacp, lever * jacr])[:, dadr]
            H = J.T @ J + reg
            z_new = np.clip(z + np.linalg.solve(H + lam * np.diag(np.diag(H)), J.T @ e - reg @ (z - z0)), lo, hi)
            e_new = error(z_new, R_t, p_t)
            cost_new = e_new @ e_new + (z_new - z0) @ reg @ (z_new - z0)
            if cost_new < cost:
                z, e, cost, lam = z_new, e_new, cost_new, lam * 0.3
            else:
                lam *= 10.0
                error(z, R_t, p_t)  # back to the accepted joints for the next Jacobian
                if lam > 1e6:
                    break
        out[k] = z
    return out


_DEMOS_PER_SNAP_WORKER = 8  # fewer demos than this per worker: a process start costs more than it saves


def snap_fingertips(m, q: np.ndarray, object_pose: np.ndarray, held: np.ndarray, contacts: np.ndarray,
                    prims, cfg, object_joint: str = "object_joint") -> np.ndarray:
    """Moves the robot fingertips in contact onto the held object's surface.

    The robot hand is larger than the human one, so matching the scaled human vectors leaves its
    fingertips off the object. At the middle fully held frame the hand joints (wrist and arm
    fixed) are solved by Gauss-Newton so that the pad of each fingertip in contact sits
    ``tip_gap`` off the collision surface and no other fingertip is closer than ``clear_offset``; the
    arm's slide joints may shift the whole hand too (a world translation, regularised more
    strongly), which absorbs the offset the hand-pose noise leaves after averaging. The change
    is added to every held frame, weighted by ``held`` (the hand is rigid on the object there,
    so one correction fits all of them); with ``rigid_hold`` the fully held frames then take
    the middle frame's snapped hand itself, carried with the object by the arm and the wrist.
    Then, before the hold (its ramp included), fingertips closer to the resting object than
    ``clear_offset`` and (``clear_hand``) penetrating hand geoms are pulled back frame by frame
    (smoothed over 5 frames, ``clear_passes`` passes).

    The demos are independent, so they are split over ``grasp.snap_workers`` processes
    (at least 8 demos each; otherwise in this process), each running :func:`_snap_demos`;
    the result is the same as in one process.

    Returns:
      ``q [N, T, 30]`` (a new array), inside the joint and coupling limits.
    """
    n = q.shape[0]
    workers = min(cfg.grasp.snap_workers or os.cpu_count() or 1, n // _DEMOS_PER_SNAP_WORKER)
    if workers <= 1:
        return _snap_demos(m, q, object_pose, held, contacts, prims, cfg, object_joint)
    import concurrent.futures
    import multiprocessing

    # spawned, not forked: the parent runs JAX's threads, which a fork would copy mid-flight
    chunks = np.array_split(np.arange(n), workers)
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
        parts = ex.map(_snap_demos, *zip(*[(m, q[c], object_pose[c], held[c], contacts[c], prims, cfg, object_joint)
                                            for c in chunks]))
        return np.concatenate(list(parts))


def _snap_demos(m, q: np.ndarray, object_pose: np.ndarray, held: np.ndarray, contacts: np.ndarray,
                prims, cfg, object_joint: str = "object_joint") -> np.ndarray:
    """:func:`snap_fingertips` in this process."""
    import mujoco
    from envs import scene
    from retarget.kinematics import joint_space
    from retarget.robots import get_robot

    gc = cfg.grasp
    robot = get_robot(cfg.retarget.robot)
    space = joint_space(m, robot.joints, cfg.retarget.coupling_tol)
    # the joint space in numpy: the per-frame solves below call it thousands of times, where a
    # jax dispatch per call would cost more than the kinematics
    E, lower, upper, offset = (np.asarray(x, np.float64)
                               for x in (space.E, space.lower, space.upper, space.offset))
    E_pinv = np.linalg.pinv(E)

    def to_q(z):
        return offset + z @ E.T

    def from_q(q):
        return (q - offset) @ E_pinv.T

    def project(q):
        return to_q(np.clip(from_q(q), lower, upper))

    # hand joints (after the arm and WRJ1/WRJ0) and the arm's world-frame slides ARTx/y/z
    hand_vars = np.asarray([k >= 8 for k in space.free])
    n_carry = _palm_carriers(m, robot)
    slide_vars = np.asarray([k < 3 for k in space.free])
    moving = hand_vars | slide_vars
    sites = [m.site(s).id for s in scene.FINGERTIP_SITES]
    d = mujoco.MjData(m)
    jac = np.zeros((3, m.nv))
    out = q.copy()
    robot_root = m.body_rootid[m.jnt_bodyid[0]]
    robot_geom = m.body_rootid[m.geom_bodyid] == robot_root
    tip_body = np.zeros(m.nbody, bool)
    tip_body[m.site_bodyid[sites]] = True
    # each site's distance to the surface when its capsule's pad touches it: the capsule's radius
    tip_target = gc.tip_gap + np.array([
        m.geom_size[g[m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE][0], 0] for g in fingertip_geoms(m)])
    object_body = m.jnt_bodyid[m.joint(object_joint).id]

    # the same model with every hand geom's contact margin at ``approach_margin``: mj_collision
    # then also reports hand geoms that are within that distance of the object or the table
    m_approach = copy.deepcopy(m)
    m_approach.geom_margin[robot_geom] = gc.approach_margin

    def hand_contacts(margin, fingers_only=False):
        """Penetrating contacts of hand geoms with anything else and (``clear_self``) with each
        other (the fingertips' distal geoms against the object only beyond the tolerance,
        never the margin; with ``fingers_only`` the palm and the arm neither): ``(depth
        residual [K], contacts)``; ``contacts`` is what :func:`contact_rows` needs for their
        Jacobian, in the same state of ``d``."""
        if not gc.clear_hand:
            return np.zeros(0), None
        mujoco.mj_collision(m_approach if margin > 0 else m, d)
        # the contacts are filtered as arrays: most of them (the margin's near misses, the
        # hand's own neighbouring geoms) are not violations, and a Python loop over every
        # contact cost 40 % of the clearing's time
        con = d.contact
        g1, g2 = con.geom[:, 0], con.geom[:, 1]
        hand1, hand2 = robot_geom[g1], robot_geom[g2]
        b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
        both = hand1 & hand2
        # a fingertip's distal geom against the object: its site's distance is a target of
        # its own, but the site sits on the capsule's axis 2 mm short of its end, so a site
        # at ``clear_offset`` still leaves the capsule's length free to lie inside the object
        tip_on_object = (tip_body[b1] & (b2 == object_body)) | (tip_body[b2] & (b1 == object_body))
        # hand against the world keeps ``margin`` (or may penetrate by the tolerance)
        bound = np.where(both | (margin <= 0) | tip_on_object, -gc.penetration_tol, margin)
        if fingers_only and margin > 0:  # at no margin every bound is the tolerance already
            palm = np.where(hand1, body_finger[b1], body_finger[b2]) < 0
            bound = np.where(palm, -gc.penetration_tol, bound)
        hit = np.flatnonzero((hand1 | hand2) & (con.dist < bound) & (gc.clear_self | ~both))
        if not hit.size:
            return np.zeros(0), None
        found = (con.frame[hit, :3], con.pos[hit], b1[hit], b2[hit], hand1[hit], both[hit])
        return gc.penetration_scale * (con.dist[hit] - bound[hit]), found

    def contact_rows(found):
        """``d dist / d qvel [K, nv]`` of the contacts ``hand_contacts`` found."""
        if found is None:
            return np.zeros((0, m.nv))
        rows = []
        for n, pos, b1, b2, hand1, both in zip(*found):  # n from geom1 to geom2: d dist = n^T (J2 - J1) dq
            if both:
                mujoco.mj_jac(m, d, jac, None, pos, b2)
                row = n @ jac
                mujoco.mj_jac(m, d, jac, None, pos, b1)
                row = row - n @ jac
            else:
                b, sign = (b1, -1.0) if hand1 else (b2, 1.0)
                mujoco.mj_jac(m, d, jac, None, pos, b)
                row = sign * (n @ jac)
            rows.append(row)
        return gc.penetration_scale * np.stack(rows)

    site_jac = np.zeros((len(sites), 3, m.nv))

    def solve(qt, pose, want_contact, move, iters, margin=0.0, fingers_only=False):
        """LM on the free variables ``move`` for one frame; returns the corrected joints."""
        R, p = pose[:3, :3], pose[:3, 3]
        _set_object(m, d, pose, object_joint)
        z = from_q(qt)
        z0 = z.copy()
        reg = np.where(hand_vars, gc.joint_weight, gc.slide_weight)

        def residual(z):
            """``(r, cost, linearisation)`` at ``z``; leaves ``d`` in that state."""
            d.qpos[:30] = to_q(z)
            mujoco.mj_kinematics(m, d)
            tips = d.site_xpos[sites]
            sdf, n = _sdf_and_normal((tips - p) @ R, prims)
            r = np.where(want_contact, sdf - tip_target, np.minimum(sdf - gc.clear_offset, 0.0))
            rc, found = hand_contacts(margin, fingers_only)
            r = np.concatenate([r, rc])
            return r, r @ r + np.sum(reg * (z - z0) ** 2), (n @ R.T, found)

        def jacobian(lin):
            """``[K, free]`` at the state ``d`` was left in by the ``residual`` call that made
            ``lin``: only accepted points need it, so rejected steps skip it."""
            normals, found = lin
            mujoco.mj_comPos(m, d)
            for j, s in enumerate(sites):  # d sdf / dq = n^T J_tip
                mujoco.mj_jacSite(m, d, site_jac[j], None, s)
            rows = np.einsum("fi,fij->fj", normals, site_jac[:, :, :30])
            return np.concatenate([rows, contact_rows(found)[:, :30]]) @ E

        r, cost, lin = residual(z)
        if not want_contact.any() and not (r < 0).any():
            return qt
        J = jacobian(lin)
        lam = 1e-4
        prior = reg + 1e-3 * ~move  # the diagonal every step adds
        diag = np.diag_indices(z.size)
        for _ in range(iters):  # Levenberg-Marquardt: accepted steps only
            J = J * move[None]
            H = J.T @ J
            H[diag] += prior
            H[diag] *= 1.0 + lam
            dz = -np.linalg.solve(H, J.T @ r + reg * (z - z0))
            z_new = np.clip(z + np.where(move, dz, 0.0), lower, upper)
            r_new, cost_new, lin = residual(z_new)
            if cost_new < cost:
                # or every residual is within 0.1 mm of its target (a contact's: of its bound,
                # which has the tolerance): the rest of the budget only trades the
                # regularisation against that last 0.1 mm, and the relative test alone never
                # stopped the clearing's solves (5 mug demos: 669 of 899 ran all 20
                # iterations, ending with a median largest residual of 0.07 mm)
                converged = cost - cost_new <= 1e-3 * cost or np.abs(r_new).max() < 1e-4
                z, r, cost, lam = z_new, r_new, cost_new, lam * 0.3
                if not converged:
                    J = jacobian(lin)
            else:
                lam *= 10.0
                converged = lam > 1e4  # even a short gradient step no longer descends
            # the budget is a cap: each residual is a collision pass, so stop once the cost
            # improves by < 0.1 % (clamp, 30 demos: 12 % less snap time, gates within noise)
            if converged:
                break
        return to_q(z)

    # which finger (thumb..little, the fingertip order) each body, joint and geom is of:
    # a body is of one finger when it is on the chain of exactly one tip site (the arm
    # and the wrist carry all five)
    def chain(body):
        out = set()
        while body > 0:
            out.add(int(body))
            body = m.body_parentid[body]
        return out

    tip_chains = [chain(m.site_bodyid[s]) for s in sites]
    body_finger = np.array([on[0] if len(on := [f for f, c in enumerate(tip_chains) if b in c]) == 1 else -1
                            for b in range(m.nbody)])
    finger_joint = body_finger[[m.jnt_bodyid[m.joint(j).id] for j in robot.joints]]
    geom_finger = body_finger[m.geom_bodyid]
    tip_geom_finger = np.full(m.ngeom, -1)
    for f, g in enumerate(fingertip_geoms(m)):
        tip_geom_finger[g] = f
    object_geom = m.geom_bodyid == object_body
    joint_range = np.array([m.joint(j).range for j in robot.joints])

    def depths(qt, part, model=m, floor=0.0):
        """``[5]`` how deep (m) each finger's geoms are inside the object, where ``d`` has it;
        ``part [ngeom]`` says which geoms are of which finger (-1: none). A finger without a
        contact reads ``floor``; with ``m_approach`` a contact is within its margin, and a
        negative depth is the distance."""
        d.qpos[:30] = qt
        mujoco.mj_kinematics(model, d)
        mujoco.mj_collision(model, d)
        g1, g2 = d.contact.geom[:, 0], d.contact.geom[:, 1]
        f = np.where(object_geom[g2], part[g1], np.where(object_geom[g1], part[g2], -1))
        depth = np.full(5, floor)
        np.maximum.at(depth, f[f >= 0], -d.contact.dist[f >= 0])
        return depth

    def tip_depth(qt, pose):
        """``[5]`` how deep each fingertip's distal geoms are inside the object at ``pose``."""
        _set_object(m, d, pose, object_joint)
        return depths(qt, tip_geom_finger)

    def close(grip, q_open, pose, want_contact):
        """``grip`` with each finger not in contact whose way from ``q_open`` enters the object
        stopped where it first comes within ``clear_offset`` of it (see ``close_path``)."""
        _set_object(m, d, pose, object_joint)
        tol = gc.penetration_tol
        for f in np.flatnonzero(~want_contact):
            mine = finger_joint == f
            path = grip.copy()
            path[mine] = q_open[mine]
            if depths(project(path), geom_finger)[f] > tol:  # already curled through: close from open
                path[mine] = np.clip(0.0, joint_range[mine, 0], joint_range[mine, 1])
            start = path[mine].copy()

            def at(s):
                path[mine] = start + s * (grip[mine] - start)
                return project(path)

            steps = np.linspace(0.0, 1.0, 17)[1:]
            if not any(depths(at(s), geom_finger)[f] > tol for s in steps):
                continue  # the way is clear: the simulated finger gets there too
            # ``m_approach`` reports the finger's geoms within its margin of the object (so a
            # clearance beyond ``approach_margin`` cannot be seen)
            clearance = min(gc.clear_offset, gc.approach_margin)
            near = lambda qq: depths(qq, geom_finger, m_approach, -1.0)[f] > -clearance
            hit = next(k for k, s in enumerate(steps) if near(at(s)))
            lo, hi = (steps[hit - 1] if hit else 0.0), steps[hit]
            for _ in range(6):  # bisection to about 1/1000 of the path
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if not near(at(mid)) else (lo, mid)
            grip = at(lo)
        return grip

    def grasp(qt, pose, want_contact, q_open=None):
        """The snapped grip of one frame. The solve is local: a finger retargeted curled
        through the object can settle with its distal capsule inside, its site outside and a
        joint at a limit (100 mustard-bottle demos: the little finger 7 mm inside in 4, the
        mug's thumb 8-10 mm in 2). Such fingers are opened (their joints set to 0 within their
        ranges: the fingers straight, the thumb at its neutral) and the solve rerun from
        there; the shallower grip is kept."""
        grip = solve(qt, pose, want_contact, moving, gc.grasp_iters)
        depth = tip_depth(grip, pose)
        deep = np.flatnonzero(depth > 2 * gc.penetration_tol)
        if deep.size:
            start = grip.copy()
            opened = np.isin(finger_joint, deep)
            start[opened] = np.clip(0.0, joint_range[opened, 0], joint_range[opened, 1])
            alt = solve(project(start), pose, want_contact, moving, gc.grasp_iters)
            if tip_depth(alt, pose).max() < depth.max():
                grip = alt
        if gc.close_path and q_open is not None:
            grip = close(grip, q_open, pose, want_contact)
        return grip

    no_contact = np.zeros(5, bool)
    # the palm can only be cleared by moving the whole hand
    pre_vars = moving if gc.clear_hand else hand_vars
    k = np.ones(5) / 5.0  # the pre-hold corrections are smoothed so they add no jerk
    for i in range(q.shape[0]):
        full = np.flatnonzero(held[i] >= 1.0)
        if full.size:
            t = int(full[full.size // 2])
            # the hand's pose before the hold (its ramp excluded): where the fingers close from
            free = np.flatnonzero(held[i, :full[0]] <= 0)
            q_open = q[i, free[-1]] if free.size else None
            dq = grasp(q[i, t], object_pose[i, t], contacts[i], q_open) - q[i, t]
            dq[3:8] = 0.0
            on = held[i] > 0
            out[i, on] = np.asarray(project(out[i, on] + held[i, on, None] * dq[None]))
            if gc.rigid_hold:
                on = np.flatnonzero(on)
                grip = out[i, t]
                rigid = np.repeat(grip[None], on.size, 0)
                rigid[:, :n_carry] = hold_arm(m, grip, object_pose[i, t], object_pose[i, on],
                                              out[i, on, :n_carry], robot.joints[:n_carry], robot.palm)
                w = gc.rigid_weight * held[i, on, None]
                out[i, on] = np.asarray(project((1.0 - w) * out[i, on] + w * rigid))
        # before the hold (the ramp into it included, so after the grasp correction above):
        # hand geoms that would poke into the resting object are pulled back (the robot's
        # longer fingers reach past the human ones during the approach). Smoothing keeps a
        # fifth of an isolated frame's correction, so frames still penetrating are solved again
        # from the smoothed poses, up to ``clear_passes`` times, then ``clear_exact_passes``
        # times without the smoothing for the frames left.
        before = np.flatnonzero(held[i] < 1.0)
        passes = gc.clear_passes + gc.clear_exact_passes
        for p in range(passes if before.size else 0):
            fix = np.zeros_like(q[i])
            for t in before:
                if held[i, t] <= 0:
                    margin, fingers_only = gc.approach_margin, False
                else:  # in the ramps only the fingers keep a margin, fading out into the hold
                    margin, fingers_only = gc.ramp_margin * (1.0 - held[i, t]), True
                fix[t] = solve(out[i, t], object_pose[i, t], no_contact, pre_vars, gc.snap_iters,
                               margin, fingers_only) - out[i, t]
            if not fix.any():
                break
            if p < gc.clear_passes:
                fix = np.stack([np.convolve(fix[:, j], k)[2:2 + fix.shape[0]] for j in range(fix.shape[1])], -1)
            fix[held[i] >= 1.0] = 0.0
            out[i] = np.asarray(project(out[i] + fix))
    return out


def balanced_grip(normals: np.ndarray, arms: np.ndarray, force: float, length: float = 0.1,
                  reg: float = 0.05, floor: float = 0.25) -> np.ndarray:
    """Fingertip force magnitudes ``[K]`` that add up to little net force and torque.

    The same force on every fingertip leaves a net push wherever the fingers are not evenly
    spread: a thumb against three fingers on a box pushes it toward the thumb with twice the
    grip, and a box standing on the table tips over. Minimises
    ``|sum_k f_k u_k|^2 + |sum_k f_k (r_k x u_k)|^2 / length^2 + reg * |f - force|^2``
    subject to ``sum_k f_k = K * force`` (the grip as a whole stays), then keeps each
    ``f_k >= floor * force``. Normal forces alone cannot always balance (friction does the
    rest), so this is a least-squares balance, not an exact one.

    Args:
      normals: ``[..., K, 3]`` unit inward normals ``u_k`` (world frame); leading dims are
        independent grips (the frames of a demo, solved in one batched call).
      arms: ``[..., K, 3]`` contact points relative to the object's centre of mass ``r_k`` (m).
      force: mean magnitude (N).
      length: the torque's lever (m): a torque of ``force * length`` counts as much as a net
        force of ``force``.

    Returns:
      ``[..., K]`` magnitudes (N).
    """
    K = normals.shape[-2]
    batch = normals.shape[:-2]
    if K == 0:
        return np.zeros(batch + (0,))
    A = np.concatenate([normals, np.cross(arms, normals) / length], -1)  # [..., K, 6]: per fingertip, its force and torque per unit
    # KKT system of the equality-constrained least squares (all forces in units of ``force``)
    kkt = np.zeros(batch + (K + 1, K + 1))
    kkt[..., :K, :K] = A @ np.swapaxes(A, -1, -2) + reg * np.eye(K)
    kkt[..., :K, K] = kkt[..., K, :K] = 1.0
    rhs = np.broadcast_to(np.concatenate([np.full(K, reg), [K]]), batch + (K + 1,))
    f = np.linalg.solve(kkt, rhs[..., None])[..., :K, 0]
    return force * np.maximum(f, floor)


def contact_ctrl(m, qpos: np.ndarray, held: np.ndarray, contacts: np.ndarray, prims, gc,
                 object_body: str = "object") -> np.ndarray:
    """Control offsets ``[N, M, nu]`` for the contact forces of the held object.

    Inverse dynamics without constraint forces gives the motion, not the grasp: a held
    object needs the fingers to press on it and the arm to carry its weight. Per control step,
    weighted by ``held [N, M]``: each fingertip in contact pushes along the inward surface
    normal (hand joints, ``J_tip^T f``) with about ``grip_force`` (``balance_grip``: the
    magnitudes of :func:`balanced_grip`), and the object's weight hangs on the
    palm at the object's centre (arm and wrist joints, ``J^T m g``). The affine actuators
    turn a joint torque ``tau`` into a control offset ``tau / (gain * gear)``.
    """
    import mujoco
    from envs import scene

    sites = [m.site(s).id for s in scene.FINGERTIP_SITES]
    palm = m.body("palm").id
    obj = m.body(object_body).id
    weight = float(m.body_subtreemass[obj]) * -float(m.opt.gravity[2])
    gain = m.actuator_gainprm[:, 0] * m.actuator_gear[:, 0]
    dof = np.asarray([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
    d = mujoco.MjData(m)
    out = np.zeros(qpos.shape[:2] + (m.nu,), np.float32)
    for i in range(qpos.shape[0]):
        frames = np.flatnonzero(held[i] > 0)
        on = np.flatnonzero(contacts[i]) if gc.grip_force > 0 else np.zeros(0, int)
        F, K = frames.size, on.size
        if F == 0:
            continue
        # MuJoCo per frame: the poses and the Jacobians of the contact sites and of the carry
        R, centre, com = np.zeros((F, 3, 3)), np.zeros((F, 3)), np.zeros((F, 3))
        tips = np.zeros((F, K, 3))
        jac_tips = np.zeros((F, K, 3, m.nv))
        jac_carry = np.zeros((F, 3, m.nv))
        for j, k in enumerate(frames):
            d.qpos[:] = qpos[i, k]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            R[j], centre[j], com[j] = d.xmat[obj].reshape(3, 3), d.xpos[obj], d.xipos[obj]
            tips[j] = d.site_xpos[sites][on]
            for c, f in enumerate(on):
                mujoco.mj_jacSite(m, d, jac_tips[j, c], None, sites[f])
            if gc.carry_weight:
                mujoco.mj_jac(m, d, jac_carry[j], None, d.xipos[obj], palm)
        # numpy for all the frames at once
        tau = np.zeros((F, m.nv))
        if K:
            local = np.einsum("fkj,fjl->fkl", tips - centre[:, None], R)  # object frame
            _, n = _sdf_and_normal(local.reshape(-1, 3), prims)
            inward = -np.einsum("fkl,fjl->fkj", n.reshape(F, K, 3), R)  # [F, K, 3] world frame
            mags = (balanced_grip(inward, tips - com[:, None], gc.grip_force)
                    if gc.balance_grip else np.full((F, K), gc.grip_force))
            # an internal force of the hand: arm and wrist do not feel it
            tau[:, 8:] += np.einsum("fkjv,fkj->fv", jac_tips[..., 8:], mags[..., None] * inward)
        if gc.carry_weight:
            tau[:, :8] += jac_carry[:, 2, :8] * weight  # J^T (0, 0, m g) on the arm and wrist
        out[i, frames] = held[i, frames, None] * tau[:, dof] / gain
    return out


def _normalize(m, ctrl: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, float]:
    """Env actions of controls (clipped to [-1, 1]) and the fraction of valid entries clipped."""
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    a = (ctrl - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    clipped = (np.abs(a) > 1.0) & (valid[..., None] > 0)
    return np.clip(a, -1.0, 1.0).astype(np.float32), float(clipped.sum() / max(valid.sum() * m.nu, 1))


# ----------------------------------------------------------------------------- translation


def blend_start(q: np.ndarray, start_q: np.ndarray, first: np.ndarray, frames: float) -> np.ndarray:
    """Robot trajectories that start at a given pose (the env's reset pose) and fade into the demo.

    Frame ``t`` of sequence ``i`` becomes ``w start_q + (1 - w) q[i, t]`` with ``w`` a
    minimum-jerk fade from 1 at frame ``first[i]`` (and before it) to 0 at ``first[i] +
    frames``: a convex combination of two poses within the joint limits stays within them.
    It is applied before the spline, so inverse dynamics sees the fade's accelerations.

    Why: the env's episodes start from its reset pose (relocate: the hand at qpos 0, fingers
    straight), while a human demo starts wherever the person's hand was; a policy cloned
    from demos that never visit the reset pose starts out of their distribution.

    Args:
      q: ``[N, T, n]`` robot joints at the video rate; start_q: ``[n]`` the start pose.
      first: ``[N]`` the (fractional) frame at which each demo's kept part begins.
      frames: length of the fade in frames (> 0).
    """
    s = np.clip((np.arange(q.shape[1])[None, :] - np.asarray(first, np.float64)[:, None]) / frames, 0.0, 1.0)
    w = (1.0 - (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5))[..., None]
    return (w * start_q + (1.0 - w) * q).astype(q.dtype)


def _kept_start_frame(mask: np.ndarray, fps: float, dt: float, horizon: int, rule: str) -> np.ndarray:
    """``[N]`` video frame at which each demo's control steps kept by the horizon rule begin."""
    T = mask.shape[1]
    last = (T - 1 - np.argmax(mask[:, ::-1] > 0, axis=1)) / fps  # s, the last valid frame
    steps = np.floor(last / dt + 1e-6).astype(int) + 1
    start = np.maximum(steps - horizon, 0) if rule == "tail" else np.zeros_like(steps)
    return start * dt * fps


def align_demos(demos, rules: TaskRules, env):
    """The task's frame alignment (:class:`TaskRules` ``align``): a horizontal shift per demo."""
    if rules.align is None:
        return demos
    u = env.unwrapped
    anchor = {"site": lambda: np.asarray(u.mj_model.body("pouring_target").pos),
              "mug": lambda: np.asarray(u.mug_pos)}[rules.align]()[:2]
    last = np.asarray(_hindsight(demos))[:, :2]
    shift = np.zeros((last.shape[0], 3), np.float32)
    shift[:, :2] = anchor[None] - last
    pose = np.array(demos.object_pose)
    pose[..., :3, 3] += shift[:, None]
    out = demos.replace(keypoints=jnp.asarray(np.asarray(demos.keypoints) + shift[:, None, None]),
                        object_pose=jnp.asarray(pose))
    if demos.joint_frames is not None:
        frames = np.array(demos.joint_frames)
        frames[..., :3, 3] += shift[:, None, None]
        out = out.replace(joint_frames=jnp.asarray(frames))
    return out


def translate(task: str, obj: str | None, source: str, *, env=None, num: int = 100, noise: str = "2cam_post",
              objective: str = "vector", seed: int = 0, cfg: TranslateConfig | None = None,
              human_batch=None) -> tuple[dict, dict]:
    """Translates human demos into a robot-demo dataset for the task's env.

    ``obj`` picks the relocate object; pour (mug) and place inside (banana) have one each
    (None or "" picks it). Task-specific rules are in :data:`TASK_RULES`.

    Returns:
      ``(dataset, summary)``: ``dataset`` has ``observations [N, H, obs]``, ``actions [N, H, 30]``,
      ``rewards [N, H]``, ``qpos [N, H, nq]``, ``qvel [N, H, nv]``, ``target [N, 3]`` (the
      mocap marker), ``held [N, H]`` (the hold weights), ``mask [N, H]`` and ``version``
      (``N``: the demos ``cfg.keep`` kept); ``summary`` the report described in the module
      docstring.
    """
    import envs
    from retarget import pipeline

    rules, obj = task_rules(task, obj)
    env = env if env is not None else envs.make(rules.env_name(task, obj))
    cfg = cfg or default_config(objective)
    from dexmv_jax import human

    speed = cfg.synth_speed or rules.synth_speed
    if human_batch is None:
        human_batch = human_demos(task, obj, source, num, noise, seed, speed, cfg.synth_grasp)
    demos = human_batch
    demos = human.fill_missing(demos)
    if cfg.smooth:
        demos = human.smooth(demos)
    demos = align_demos(demos, rules, env)
    m = env.mj_model
    t0 = time.perf_counter()
    kp = np.asarray(demos.keypoints)
    mask = np.asarray(demos.mask, np.float32) * np.asarray(demos.object_mask, np.float32)
    object_pose = np.asarray(demos.object_pose)
    gc = cfg.grasp
    held = held_weights(object_pose, mask, gc.hold_threshold, gc.ramp_frames, release=rules.release,
                        confirm=gc.hold_confirm)
    if gc.stabilize:
        settle = table_rest(m, rules.object_joint, gc.settle_tilt_deg) if gc.settle else None
        object_pose = rest_object(object_pose, held, mask, release=rules.release, settle=settle)
        kp = stabilize_grasp(kp, object_pose, held)
    jf = None if demos.joint_frames is None else np.asarray(demos.joint_frames)
    temporal = None if gc.hold_temporal or not gc.stabilize else 1.0 - held
    q, solve_info = pipeline.retarget_batch(m, kp, has_wrist=True, joint_frames=jf, mask=mask,
                                            config=cfg.retarget, temporal_weight=temporal)
    q = np.array(q)
    prims = _collision_primitives(env, obj)
    contacts = grasp_contacts(m, kp, object_pose, held, prims, gc)
    t_snap = time.perf_counter()
    if gc.snap:
        q = snap_fingertips(m, q, object_pose, held, contacts, prims, cfg, rules.object_joint)
    t_snap = time.perf_counter() - t_snap
    t_retarget = time.perf_counter() - t0
    if cfg.start == "env":
        from retarget.kinematics import joint_ids
        from retarget.robots import get_robot

        qadr = [m.jnt_qposadr[j] for j in joint_ids(m, get_robot(cfg.retarget.robot).joints)]
        start_q = np.asarray(env.sample_init(jax.random.PRNGKey(0))[0])[qadr]
        dt = float(cfg.retarget.actions.control_dt)
        first = _kept_start_frame(mask, float(demos.fps), dt, env.horizon, cfg.horizon_rule)
        q = blend_start(q, start_q, first, cfg.start_blend * float(demos.fps))
    base = np.asarray(m.qpos0, np.float32)
    actions, qpos, qvel, qacc, ainfo = pipeline.estimate_actions(env.unwrapped.mjx_compatible_model(), q, demos.fps, mask=mask,
                                                                 base_qpos=base, config=cfg.retarget)
    actions, qpos, qvel = (np.array(x) for x in (actions, qpos, qvel))
    valid = np.asarray(ainfo.mask)
    times = np.asarray(ainfo.time)
    ctrl = np.array(ainfo.ctrl)
    clip_fraction = float(ainfo.clip_fraction)
    N, M = actions.shape[:2]
    obj_adr = m.jnt_qposadr[m.joint(rules.object_joint).id]
    obj_dof = m.jnt_dofadr[m.joint(rules.object_joint).id]
    if rules.target == "last_object":
        targets = np.asarray(_hindsight(demos))
    else:
        targets = np.broadcast_to(np.asarray(env.sample_init(jax.random.PRNGKey(0))[2])[0], (N, 3))
    for i in range(N):
        qpos[i, :, obj_adr:obj_adr + 7] = _interp_object(object_pose[i][mask[i] > 0], demos.fps, times)
        # object velocity by finite differences of the interpolated positions
        qvel[i, :, obj_dof:obj_dof + 3] = np.gradient(qpos[i, :, obj_adr:obj_adr + 3], times, axis=0)
        qvel[i, :, obj_dof + 3:obj_dof + 6] = 0.0
    qpos = _start_extra_bodies(env, qpos, obj_adr)
    held100 = np.stack([np.interp(times * demos.fps, np.arange(held.shape[1]), h) for h in held])
    if gc.grip_force > 0 or gc.carry_weight:
        ctrl = ctrl + contact_ctrl(m, qpos, held100, contacts, prims, gc, rules.object_body)
        actions, clip_fraction = _normalize(m, ctrl, valid)
    # horizon rule
    H = env.horizon
    lengths = valid.sum(1).astype(int)
    out_q = np.zeros((N, H, m.nq), np.float32)
    out_v = np.zeros((N, H, m.nv), np.float32)
    out_a = np.zeros((N, H, actions.shape[-1]), np.float32)
    out_held = np.zeros((N, H), np.float32)
    out_mask = np.zeros((N, H), np.float32)
    for i in range(N):
        L = lengths[i]
        start = max(0, L - H) if cfg.horizon_rule == "tail" else 0
        stop = min(L, start + H)
        n = stop - start
        out_q[i, :n], out_v[i, :n], out_a[i, :n] = qpos[i, start:stop], qvel[i, start:stop], actions[i, start:stop]
        out_held[i, :n] = held100[i, start:stop]
        out_mask[i, :n] = 1.0
        if n < H:  # pad by holding the last state (masked out)
            out_q[i, n:], out_v[i, n:], out_a[i, n:] = out_q[i, n - 1], 0.0, out_a[i, n - 1]
    dt = float(times[1] - times[0])
    from retarget import tracking

    mocap = targets[:, None, :].astype(np.float32)
    tinfo: dict = {}
    sim_q = None  # the open-loop replay of the dataset's actions, where one is run here
    t_track = time.perf_counter()
    if cfg.track is not None and cfg.track.enabled:
        out_a, sim_q, tinfo = track_with_retries(env, out_q, out_v, out_a, out_mask, mocap, cfg.track, dt, obj_adr)
        clip_fraction = tinfo["clipped_action_fraction"]
        out_q = _simulated_extra_bodies(env, out_q, sim_q, obj_adr)
    elif cfg.states == "replay":
        _, sim_q, tinfo = tracking.track_actions(env, out_q, out_v, out_a, out_mask, mocap, tracking.OPEN_LOOP,
                                                 dt=dt)
    t_track = time.perf_counter() - t_track
    ref_q, ref_v = out_q, out_v
    if cfg.states == "replay":
        # state t + 1 is the one after action t (the replay's sim_q[t])
        out_q = np.concatenate([ref_q[:, :1], sim_q[:, :-1]], 1).astype(np.float32)
        out_v = np.concatenate([ref_v[:, :1], tinfo["qvel"][:, :-1]], 1).astype(np.float32)
    obs, rewards = demo_observations(env, out_q, out_v, targets)
    dataset = {
        "observations": obs, "actions": out_a, "rewards": rewards * out_mask, "qpos": out_q, "qvel": out_v,
        "target": targets.astype(np.float32), "held": out_held, "mask": out_mask,
        "version": np.asarray(DATASET_VERSION), "fps": np.asarray(demos.fps),
        "source": np.asarray(str(demos.source)), "task": np.asarray(task), "object": np.asarray(obj),
    }
    summary = {
        "num_demos": int(N), "control_steps": int(out_mask.sum()),
        "tsv_residual_mm": 1000.0 * float(np.asarray(solve_info.tsv_error)[mask > 0].mean()),
        "limit_hit_fraction": float(np.mean(np.asarray(solve_info.limit_hits)[mask > 0] > 0)),
        "clipped_action_fraction": clip_fraction,
        "contact_fingers_mean": float(contacts.sum(1).mean()),
        # demos per tracking gain set kept (the configured gains, then track.retries)
        "tracking_gain_sets": [int(c) for c in tinfo["gain_set_counts"]] if "gain_set_counts" in tinfo else [],
        "retarget_seconds": t_retarget, "snap_seconds": t_snap, "tracking_seconds": t_track,
        "total_seconds": time.perf_counter() - t0,
    }
    # the gates compare the replay with the reference motion, whichever states the dataset holds
    reference = dict(dataset, qpos=ref_q, qvel=ref_v)
    replayed = replay_report(env, reference, obj_adr, per_demo=True, sim_q=sim_q)
    outcome = {"lifted": replayed.pop("replay_lifted"), "success": replayed.pop("replay_succeeded")}
    summary.update(replayed)
    summary.update(contact_report(env, obj, reference, rules.object_body, obj_adr))
    summary.update(keep_rule=cfg.keep, translated_demos=int(N))
    if cfg.keep != "all":
        keep = outcome[cfg.keep]
        if not keep.any():
            raise ValueError(f"keep={cfg.keep!r} kept none of the {N} demos (their open-loop replays: "
                             f"{int(outcome['lifted'].sum())} lifted, {int(outcome['success'].sum())} "
                             f"succeeded); translate more demos or use keep=all")
        dataset = {k: v[keep] if v.ndim and v.shape[0] == N else v for k, v in dataset.items()}
        summary["num_demos"] = int(keep.sum())
        summary["control_steps"] = int(dataset["mask"].sum())
    return dataset, summary


def _extra_slice(m, obj_adr: int) -> slice:
    """qpos entries after the robot's 30 and the object's 7 (pour: the water particles)."""
    return slice(obj_adr + 7, m.nq) if obj_adr + 7 < m.nq else slice(0, 0)


def _start_extra_bodies(env, qpos: np.ndarray, obj_adr: int) -> np.ndarray:
    """Bodies human video does not see (pour's water) start where the env's reset puts them.

    The water fills the mug at the start: its slide coordinates carry the mug's horizontal
    offset from its model position, as in the env's reset; the later states come from the
    tracked replay (:func:`_simulated_extra_bodies`).
    """
    m = env.mj_model
    extra = _extra_slice(m, obj_adr)
    if extra.stop == extra.start:
        return qpos
    n = extra.stop - extra.start
    joints = [j for j in range(m.njnt) if extra.start <= m.jnt_qposadr[j] < extra.stop]
    if n % 3 or any(m.jnt_type[j] != 2 for j in joints):  # mjJNT_SLIDE
        raise ValueError(f"cannot start the {n} qpos entries after the object: expected x/y/z slides")
    offset = np.zeros(3, qpos.dtype)
    out = qpos.copy()
    for i in range(qpos.shape[0]):
        offset[:2] = qpos[i, 0, obj_adr:obj_adr + 2] - m.qpos0[obj_adr:obj_adr + 2]
        out[i, :, extra] = np.tile(offset, n // 3)
    return out


def _simulated_extra_bodies(env, qpos: np.ndarray, sim_q: np.ndarray, obj_adr: int) -> np.ndarray:
    """Demo states whose unobserved bodies (pour's water) are the tracked replay's."""
    extra = _extra_slice(env.mj_model, obj_adr)
    if extra.stop == extra.start:
        return qpos
    out = qpos.copy()
    out[:, 1:, extra] = sim_q[:, :-1, extra]  # sim_q[t] is the state after action t
    return out


def _hindsight(demos) -> jax.Array:
    from dexmv_jax import human

    return human.hindsight_goal(demos.replace(mask=demos.mask * demos.object_mask))


def demo_observations(env, qpos: np.ndarray, qvel: np.ndarray, targets: np.ndarray):
    """The env's observations and rewards on demo states ``qpos [N, H, nq]``."""
    N, H, _ = qpos.shape
    mocap = np.broadcast_to(targets[:, None, None, :], (N, H, 1, 3))
    obs, rew = _obs_reward(env)(qpos.reshape(N * H, -1), qvel.reshape(N * H, -1), mocap.reshape(N * H, 1, 3))
    return np.asarray(obs).reshape(N, H, -1), np.asarray(rew).reshape(N, H)


@functools.lru_cache(maxsize=8)
def _obs_reward(env):
    """The env's jitted, vmapped observation and reward of states (one per env)."""

    def one(q, v, mp):
        state = env.reset_to(jax.random.PRNGKey(0), q, v, mp)
        reward, _ = env.evaluate(state.physics, state.info)
        return state.obs, reward

    return jax.jit(jax.vmap(one))


def replay_outcomes(env, qpos: np.ndarray, sim_q: np.ndarray, mask: np.ndarray, target: np.ndarray,
                    obj_adr: int = 30) -> dict:
    """Per demo, how a replay went against its demo states.

    Args:
      qpos: ``[N, H, nq]`` demo states; ``sim_q [N, H, nq]`` the replay's state after each
        action (``sim_q[:, t]`` is compared with ``qpos[:, t + 1]``); ``mask [N, H]``;
        ``target [N, 3]`` the episode's mocap marker.

    Returns:
      ``[N]`` arrays: ``finger_sq`` (the sum over valid steps of the mean squared finger-joint
      error), ``arm_sum`` (the sum of the largest arm-slide error), ``steps`` (valid steps
      compared), ``finger_rmse`` (rad), ``lifted`` (the object rose by >= 2 cm), ``success``
      (the env's, at the last valid state) and, where the env has one, ``score``.
    """
    ref, sim, m = qpos[:, 1:], sim_q[:, :-1], mask[:, 1:] > 0
    finger_sq = np.where(m, ((sim[..., 6:30] - ref[..., 6:30]) ** 2).mean(-1), 0.0).sum(1)
    arm_sum = np.where(m, np.abs(sim[..., :3] - ref[..., :3]).max(-1), 0.0).sum(1)
    steps = m.sum(1)
    z = obj_adr + 2
    lifted = (np.where(m, sim[..., z], -np.inf).max(1) - qpos[:, 0, z]) >= 0.02
    last = np.maximum(mask.sum(1).astype(int) - 2, 0)  # the state after the last valid action
    final = sim_q[np.arange(len(qpos)), last]
    metrics = _final_metrics(env)(jnp.asarray(final), jnp.asarray(target[:, None, :]))
    out = {"finger_sq": finger_sq, "arm_sum": arm_sum, "steps": steps,
           "finger_rmse": np.sqrt(finger_sq / np.maximum(steps, 1)), "lifted": lifted,
           "success": np.asarray(metrics["success"]) > 0.5}
    if "score" in metrics:
        out["score"] = np.asarray(metrics["score"])
    return out


def replay_report(env, dataset: dict, obj_adr: int = 30, per_demo: bool = False,
                  sim_q: np.ndarray | None = None) -> dict:
    """Open-loop replay of the estimated actions from each demo's first state.

    Reports the finger-joint RMSE and arm position error against the demo states, the
    fraction of replays that lift the object by >= 2 cm, and the env's ``success`` and
    ``score`` (its task metric; relocate has none) at each replay's last valid state;
    ``per_demo`` adds ``replay_lifted`` and ``replay_succeeded`` (``[N]`` bool) of each demo.
    ``sim_q [N, H, nq]``, when given, is that replay already run (the tracked replay whose
    actions the dataset holds: the simulator is deterministic, so replaying them again gives
    the same states), and is not run again.
    """
    from retarget import tracking

    q, a, mask, target = (dataset[k] for k in ("qpos", "actions", "mask", "target"))
    if sim_q is None:
        sim_q = tracking.replay(env, q, dataset["qvel"], a, mask, target[:, None, :])
    elif sim_q.shape != q.shape:
        raise ValueError(f"sim_q has shape {sim_q.shape}; expected the demo states' {q.shape}")
    o = replay_outcomes(env, q, sim_q, mask, target, obj_adr)
    steps = max(o["steps"].sum(), 1)
    out = {"replay_finger_rmse_rad": float(np.sqrt(o["finger_sq"].sum() / steps)),
           "replay_arm_error_m": float(o["arm_sum"].sum() / steps),
           "replay_lift_fraction": float(o["lifted"].mean()),
           "replay_success": float(o["success"].mean())}
    if "score" in o:
        out["replay_score"] = float(np.mean(o["score"]))
    if per_demo:
        out.update(replay_lifted=o["lifted"], replay_succeeded=o["success"])
    return out


def choose_gain_sets(finger_rmse: np.ndarray, lifted: np.ndarray, success: np.ndarray) -> np.ndarray:
    """Per demo, the gain set whose replay it keeps (``retarget.tracking.TrackConfig.retries``).

    Args:
      finger_rmse, lifted, success: ``[K, N]`` each: the replay of demo n under gain set k
        (set 0: the configured gains).

    Returns:
      ``[N]`` int: the set with the lowest finger RMSE among those whose replay lifts and
      succeeds wherever set 0's does (set 0 always qualifies), so a retry never costs a demo
      its lift or its success.
    """
    ok = (lifted >= lifted[:1]) & (success >= success[:1])
    return np.where(ok, finger_rmse, np.inf).argmin(0)


def track_with_retries(env, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray, mask: np.ndarray,
                       mocap: np.ndarray, cfg, dt: float, obj_adr: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`retarget.tracking.track_actions` under each of ``tracking.gain_sets(cfg)``, every
    demo keeping the replay :func:`choose_gain_sets` picks (the arguments and the returns are
    ``track_actions``'s; ``info`` adds ``gain_set [N]``, the set each demo kept, and
    ``gain_set_counts [K]``)."""
    from retarget import tracking

    sets = tracking.gain_sets(cfg)
    a, sim_q, info = tracking.track_actions(env, qpos, qvel, actions, mask, mocap, sets[0], dt=dt)
    a, sim_q, sim_v = np.array(a), np.array(sim_q), np.array(info["qvel"])  # writable: the retries fill rows
    choice = np.zeros(len(qpos), int)
    if len(sets) > 1:
        o = replay_outcomes(env, qpos, sim_q, mask, mocap[:, 0], obj_adr)
        retry = np.flatnonzero(o["finger_rmse"] > cfg.retry_above)
        if retry.size:
            tried = [(a[retry], sim_q[retry], sim_v[retry], o["finger_rmse"][retry], o["lifted"][retry],
                      o["success"][retry])]
            sub = (qpos[retry], qvel[retry], actions[retry], mask[retry], mocap[retry])
            for s in sets[1:]:
                a_k, q_k, info_k = tracking.track_actions(env, *sub, s, dt=dt)
                o_k = replay_outcomes(env, sub[0], q_k, sub[3], sub[4][:, 0], obj_adr)
                tried.append((a_k, q_k, info_k["qvel"], o_k["finger_rmse"], o_k["lifted"], o_k["success"]))
            pick = choose_gain_sets(*(np.stack([t[j] for t in tried]) for j in (3, 4, 5)))
            for k in range(1, len(sets)):
                rows = pick == k
                a[retry[rows]], sim_q[retry[rows]], sim_v[retry[rows]] = (x[rows] for x in tried[k][:3])
            choice[retry] = pick
    info = {"qvel": sim_v, "clipped_action_fraction": tracking.clipped_fraction(a, mask), "gain_set": choice,
            "gain_set_counts": np.bincount(choice, minlength=len(sets))}
    return a, sim_q, info


@functools.lru_cache(maxsize=8)
def _final_metrics(env):
    """The env's jitted, vmapped metrics of states (one per env, like the tracked replay)."""

    @jax.jit
    @jax.vmap
    def f(q, mocap):
        state = env.reset_to(jax.random.PRNGKey(0), q, None, mocap)
        return env.evaluate(state.physics, state.info)[1]

    return f


def contact_report(env, obj: str, dataset: dict, object_body: str = "object", obj_adr: int = 30) -> dict:
    """Hold-phase fingertips against the object's collision geoms (demo states).

    The hold phase is every state where the demo's object is more than 2 cm above its start
    and, where the dataset has ``held``, fully held (place inside lets go in the mug).
    Passes when at least 3 fingertips including the thumb are within 1 cm of the surface and
    none is more than 5 mm inside it. A fingertip is its distal collision capsule, measured
    with MuJoCo's own geom distance: the tip sites sit on the capsules' axes, a radius (7 mm,
    the thumb 9 mm) inside the pad, so a site's distance would count a thumb touching the
    object as 9 mm away and hide a capsule lying inside it.
    """
    import mujoco

    m = env.mj_model
    d = mujoco.MjData(m)
    body = m.body(object_body).id
    object_geoms = np.flatnonzero((m.geom_bodyid == body) & _collides(m))
    tip_geoms = fingertip_geoms(m)
    if object_geoms.size == 0 or any(g.size == 0 for g in tip_geoms):
        raise ValueError(f"{obj}: the model lacks collision geoms on {object_body!r} or on a fingertip")
    reach = 0.05  # distances beyond this are reported as this (only < 1 cm matters)
    q, mask = dataset["qpos"], dataset["mask"]
    held = dataset.get("held", np.ones_like(mask))
    z = obj_adr + 2
    ok_frames, deep, inside_max = [], [], 0.0
    for i in range(q.shape[0]):
        z0 = q[i, 0, z]
        for t in np.flatnonzero((mask[i] > 0) & (held[i] >= 1.0) & (q[i, :, z] > z0 + 0.02))[::5]:
            d.qpos[:] = q[i, t]
            mujoco.mj_kinematics(m, d)
            dist = np.array([min(mujoco.mj_geomDistance(m, d, int(a), int(b), reach, None)
                                 for a in tips for b in object_geoms) for tips in tip_geoms])
            near = dist < 0.01
            deep.append(bool(dist.min() <= -0.005))
            ok_frames.append(bool(near[0] and near.sum() >= 3 and not deep[-1]))
            inside_max = max(inside_max, float(-dist.min()))
    return {"hold_frames_checked": len(ok_frames),
            "hold_contact_pass_fraction": float(np.mean(ok_frames)) if ok_frames else 0.0,
            "hold_deep_fraction": float(np.mean(deep)) if deep else 0.0,
            "hold_max_penetration_m": inside_max}


# ----------------------------------------------------------------------------- I/O and CLI


def save_dataset(path: str | Path, dataset: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **dataset)
    tmp.replace(path)
    return path


def format_summary(summary: dict) -> str:
    rows = [
        ("demos", f"{summary['num_demos']}" + (
            f" of {summary['translated_demos']} (keep={summary['keep_rule']})"
            if summary.get("keep_rule", "all") != "all" else "")),
        ("mean TSV residual (mm)", f"{summary['tsv_residual_mm']:.1f}"),
        ("frames with a joint at a limit", f"{100 * summary['limit_hit_fraction']:.1f} %"),
        ("clipped actions", f"{100 * summary['clipped_action_fraction']:.2f} %"),
        ("fingers in contact per grasp", f"{summary['contact_fingers_mean']:.1f}"),
        ("demos per tracking gain set", " / ".join(map(str, summary.get("tracking_gain_sets", []))) or "-"),
        ("replay finger RMSE (rad)", f"{summary['replay_finger_rmse_rad']:.3f}"),
        ("replay arm error (m)", f"{summary['replay_arm_error_m']:.4f}"),
        ("replay lifts object >= 2 cm", f"{100 * summary['replay_lift_fraction']:.0f} %"),
        ("replay success", f"{100 * summary['replay_success']:.0f} %"),
        ("replay score (task metric)", f"{summary['replay_score']:.3f}" if "replay_score" in summary else "-"),
        ("hold frames passing the fingertip check", f"{100 * summary['hold_contact_pass_fraction']:.0f} %"),
        ("hold frames with a fingertip > 5 mm inside", f"{100 * summary['hold_deep_fraction']:.0f} %"),
        ("max fingertip penetration (mm)", f"{1000 * summary['hold_max_penetration_m']:.1f}"),
        ("translation time (s)", f"{summary['total_seconds']:.1f}"),
    ]
    w = max(len(r[0]) for r in rows)
    return "\n".join([f"| {'quantity':<{w}} | value |", f"|{'-' * (w + 2)}|-------|"]
                     + [f"| {k:<{w}} | {v} |" for k, v in rows])


def main(argv=None) -> dict:
    from dexmv_jax import config as config_lib

    p = argparse.ArgumentParser(prog="python -m experiments.translate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="relocate", choices=sorted(TASK_RULES))
    p.add_argument("--obj", default=None, help="relocate: the object (required); pour and place "
                                               "inside have one each")
    p.add_argument("--source", default="synthetic")
    p.add_argument("--out", required=True)
    p.add_argument("--num", type=int, default=100)
    p.add_argument("--noise", default="2cam_post")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objective", default="vector", choices=["vector", "fingertip", "position"])
    p.add_argument("--video", default=None, help="mp4 of the first demo's replay (default: beside --out)")
    p.add_argument("overrides", nargs="*", help="key.sub=value overrides of the translation config "
                                                "(retarget.alpha=0, horizon_rule=head, ...)")
    args = p.parse_args(argv)
    cfg = config_lib.apply_overrides(default_config(args.objective), args.overrides)
    dataset, summary = translate(args.task, args.obj, args.source, num=args.num, noise=args.noise,
                                 objective=args.objective, seed=args.seed, cfg=cfg)
    out = save_dataset(args.out, dataset)
    print(format_summary(summary))
    print(f"wrote {out}")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
