"""Why a demo's open-loop replay does or does not lift the object: per-demo inspection.

    python -m benchmarks.bench_replay --env relocate-mustard_bottle --demos runs/tr/bottle20.npz
    python -m benchmarks.bench_replay --env relocate-sugar_box --demos runs/tr/box100.npz --per-demo

Replays each demo of a robot-demo dataset of ``experiments.translate`` open loop from its
first state (as the translation's gates do) and compares the replay with the dataset's states,
the reference motion. Use a dataset made with the default ``states=reference``: one made with
``states=replay`` holds the replay itself, and every difference below is then zero.

For each demo, ``--offset`` control steps after its hold begins (the first fully held step,
``held >= 1``), it measures:

- ``tilt at hold (deg)``: the replayed object's rotation from its first orientation at the
  hold's first step (an object knocked over before the hand closes shows tens of degrees);
- ``hand contacts``: MuJoCo contacts between the hand and the object in the replay;
- ``palm err (mm)``: the replayed palm's distance from the reference palm, in the world
  (``world``) and relative to the object (``obj frame``: what the grasp depends on);
- ``obj shift (mm)``: the replayed object's distance from the reference object (which has
  moved by ``hold_threshold``, 1.5 cm, when the hold begins: it starts where the object is seen
  to leave its rest);
- ``obj moved (mm)``: the replayed object's distance from its first position (a push);
- ``finger rmse (deg)``: the 24 hand joints against the reference; ``finger rmse hold (deg)``
  the same over every fully held step (a finger the object stops off its reference shows here);
- ``3-tip gap (mm)``: the mean distance from the object of the 3 fingertips nearest to it,
  replay and reference (fingertip capsules against the object's collision geoms, MuJoCo's
  geom distance; negative inside), and the thumb's;
- ``first touch (steps before hold)``: how long before the hold's first step the replayed hand
  first touches the object (0: not before the hold), and ``palm first (%)`` whether a palm
  geom is among the hand geoms of that first contact (a palm that meets a standing object
  before the fingers close pushes it);
- ``ref first touch (steps before hold)`` the same for the reference hand, and ``ref deepest
  before ramp (mm)`` how far the reference hand reaches into the resting object before the
  ramp into the hold (hold weight 0; MuJoCo's contact depth, 0: never inside): the simulated
  hand cannot follow a reference through the object, so it pushes the object there.

After the table, the replay's finger error over all demos is split by phase (before the ramp,
the ramp, the hold): each phase's RMSE and share of the squared error.

Demos fall into four outcomes: ``lifted`` (the replay lifts the object >= ``--lift`` m at
some step), ``tipped`` (not lifted, tilted more than ``--tipped`` deg at the hold),
``no contact`` (not lifted, upright, no hand contact at the inspected step) and ``contact``
(the rest). The table prints each outcome's count and the means of its demos;
``--per-demo`` adds a row per demo.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks import OBJ_ADR, print_rows, require_relocate  # noqa: E402

OUTCOMES = ("lifted", "tipped", "no contact", "contact")
COLUMNS = ("tilt at hold (deg)", "hand contacts", "palm err world (mm)", "palm err obj frame (mm)",
           "obj shift (mm)", "obj moved (mm)", "finger rmse (deg)", "3-tip gap replay (mm)", "3-tip gap ref (mm)",
           "thumb gap replay (mm)", "thumb gap ref (mm)", "first touch (steps before hold)", "palm first (%)",
           "finger rmse hold (deg)", "ref first touch (steps before hold)", "ref deepest before ramp (mm)")


def _quat_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (deg) between unit quaternions ``a [4]`` and ``b [4]``."""
    c = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(2.0 * np.arccos(min(c, 1.0))))


class _Probe:
    """MuJoCo kinematics of one state: palm and object poses, fingertip gaps, hand contacts."""

    def __init__(self, m, object_body: str = "object", palm: str = "palm", reach: float = 0.05):
        import mujoco

        from envs import scene
        from experiments.translate import fingertip_geoms

        self.mujoco, self.m, self.d = mujoco, m, mujoco.MjData(m)
        self.obj, self.palm = m.body(object_body).id, m.body(palm).id
        collides = (m.geom_contype | m.geom_conaffinity) != 0
        self.obj_geoms = np.flatnonzero((m.geom_bodyid == self.obj) & collides)
        self.tip_geoms = fingertip_geoms(m)  # thumb first (scene.FINGERTIP_SITES)
        self.hand = np.zeros(m.ngeom, bool)
        self.hand[scene.hand_geom_ids(m)] = True
        self.palm_geoms = {g for g in scene.hand_geom_ids(m) if m.geom(int(g)).name.startswith("C_palm")}
        if self.obj_geoms.size == 0 or any(g.size == 0 for g in self.tip_geoms):
            raise ValueError(f"the model lacks collision geoms on {object_body!r} or on a fingertip")
        self.reach = reach  # gaps beyond it read as it (only the near ones matter)

    def __call__(self, qpos: np.ndarray, contacts: bool = False) -> dict:
        mj, m, d = self.mujoco, self.m, self.d
        if contacts:
            touch = self.touching(qpos)  # leaves ``d`` at ``qpos``, its kinematics done too
        else:
            d.qpos[:] = qpos
            mj.mj_kinematics(m, d)
        R, p = d.xmat[self.obj].reshape(3, 3), d.xpos[self.obj].copy()
        gaps = np.array([min(mj.mj_geomDistance(m, d, int(a), int(b), self.reach, None)
                             for a in tips for b in self.obj_geoms) for tips in self.tip_geoms])
        out = {"palm": d.xpos[self.palm].copy(), "palm_local": R.T @ (d.xpos[self.palm] - p), "obj": p,
               "gaps": gaps}
        if contacts:
            out["contacts"] = len(touch)
        return out

    def touching(self, qpos: np.ndarray) -> np.ndarray:
        """The hand geoms of the contacts between the hand and the object at ``qpos`` (one
        per contact)."""
        return self.contacts(qpos)[0]

    def contacts(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(hand geoms [K], distances [K])`` of the contacts between the hand and the
        object at ``qpos`` (a negative distance is inside)."""
        mj, m, d = self.mujoco, self.m, self.d
        d.qpos[:] = qpos
        mj.mj_forward(m, d)
        g1, g2 = d.contact.geom1[:d.ncon], d.contact.geom2[:d.ncon]
        dist = d.contact.dist[:d.ncon]
        on1, on2 = (m.geom_bodyid[g1] == self.obj) & self.hand[g2], (m.geom_bodyid[g2] == self.obj) & self.hand[g1]
        return np.r_[g2[on1], g1[on2]], np.r_[dist[on1], dist[on2]]


def inspect_demos(m, ref_q: np.ndarray, sim_q: np.ndarray, mask: np.ndarray, held: np.ndarray, *,
                  offset: int = 30, lift: float = 0.02, tipped: float = 20.0) -> list[dict]:
    """One row per demo (the module docstring's columns plus ``outcome``; demos never fully
    held have no hold and are left out).

    Args:
      m: the env's MuJoCo model (relocate layout: the object's free joint at qpos 30).
      ref_q: ``[N, T, nq]`` the dataset's (reference) states.
      sim_q: ``[N, T, nq]`` the replay's states, aligned with ``ref_q`` (``sim_q[:, t]`` is the
        replayed state that ``ref_q[:, t]`` is the reference of).
      mask, held: ``[N, T]`` valid steps and the hold weight of the dataset.
    """
    if ref_q.shape != sim_q.shape or ref_q.shape[:2] != mask.shape or mask.shape != held.shape:
        raise ValueError(f"shapes disagree: ref_q {ref_q.shape}, sim_q {sim_q.shape}, mask {mask.shape}, "
                         f"held {held.shape} (want [N, T, nq], [N, T, nq], [N, T], [N, T])")
    probe = _Probe(m)
    z, quat = OBJ_ADR + 2, slice(OBJ_ADR + 3, OBJ_ADR + 7)
    rows = []
    for i in range(ref_q.shape[0]):
        valid = np.flatnonzero(mask[i] > 0)
        hold = np.flatnonzero((mask[i] > 0) & (held[i] >= 1.0))
        if hold.size == 0:
            continue
        h, t = hold[0], min(hold[0] + offset, valid[-1])
        ref, sim = probe(ref_q[i, t]), probe(sim_q[i, t], contacts=True)
        first, palm_first = h, False
        for s in range(h):
            touch = probe.touching(sim_q[i, s])
            if touch.size:
                first, palm_first = s, bool(probe.palm_geoms & set(touch.tolist()))
                break
        ref_first, deepest = h, 0.0
        for s in range(h):
            touch, dist = probe.contacts(ref_q[i, s])
            if touch.size:
                ref_first = min(ref_first, s)  # the first s that touches
                if held[i, s] <= 0:
                    deepest = max(deepest, -float(dist.min()))
        row = {
            "demo": i,
            "lifted": bool(sim_q[i, valid, z].max() - sim_q[i, 0, z] >= lift),
            "tilt at hold (deg)": _quat_angle_deg(sim_q[i, 0, quat], sim_q[i, h, quat]),
            "hand contacts": float(sim["contacts"]),
            "palm err world (mm)": 1000 * float(np.linalg.norm(sim["palm"] - ref["palm"])),
            "palm err obj frame (mm)": 1000 * float(np.linalg.norm(sim["palm_local"] - ref["palm_local"])),
            "obj shift (mm)": 1000 * float(np.linalg.norm(sim["obj"] - ref["obj"])),
            "obj moved (mm)": 1000 * float(np.linalg.norm(sim_q[i, t, OBJ_ADR:z + 1] - sim_q[i, 0, OBJ_ADR:z + 1])),
            "finger rmse (deg)": float(np.degrees(np.sqrt(np.mean((sim_q[i, t, 6:30] - ref_q[i, t, 6:30]) ** 2)))),
            "3-tip gap replay (mm)": 1000 * float(np.sort(sim["gaps"])[:3].mean()),
            "3-tip gap ref (mm)": 1000 * float(np.sort(ref["gaps"])[:3].mean()),
            "thumb gap replay (mm)": 1000 * float(sim["gaps"][0]),
            "thumb gap ref (mm)": 1000 * float(ref["gaps"][0]),
            "first touch (steps before hold)": float(h - first),
            "palm first (%)": 100.0 * palm_first,
            "finger rmse hold (deg)": float(np.degrees(np.sqrt(np.mean((sim_q[i, hold, 6:30]
                                                                         - ref_q[i, hold, 6:30]) ** 2)))),
            "ref first touch (steps before hold)": float(h - ref_first),
            "ref deepest before ramp (mm)": 1000 * deepest,
        }
        if row["lifted"]:
            row["outcome"] = "lifted"
        elif row["tilt at hold (deg)"] > tipped:
            row["outcome"] = "tipped"
        else:
            row["outcome"] = "no contact" if row["hand contacts"] == 0 else "contact"
        rows.append(row)
    return rows


def finger_error_by_phase(ref_q: np.ndarray, sim_q: np.ndarray, mask: np.ndarray, held: np.ndarray) -> dict:
    """``phase -> {steps, rmse (deg), share (%)}`` of the replay's finger error (the 24 hand
    joints, ``[N, T, nq]`` states as in :func:`inspect_demos`) over the valid steps before the
    ramp (hold weight 0), in the ramp (between 0 and 1) and in the hold (1); ``share`` is the
    phase's part of the squared error summed over all of them."""
    e2 = ((sim_q[..., 6:30] - ref_q[..., 6:30]) ** 2).mean(-1)
    valid = mask > 0
    phases = {"before the ramp": valid & (held <= 0), "ramp": valid & (held > 0) & (held < 1),
              "hold": valid & (held >= 1)}
    total = max(float(e2[valid].sum()), 1e-30)
    return {name: {"steps": float(on.sum()),
                   "rmse (deg)": float(np.degrees(np.sqrt(e2[on].mean()))) if on.any() else 0.0,
                   "share (%)": 100.0 * float(e2[on].sum()) / total}
            for name, on in phases.items()}


def summarize(rows: list[dict]) -> dict:
    """``outcome -> {demos, share, the columns' means}`` (``all`` last)."""
    groups = {o: [r for r in rows if r["outcome"] == o] for o in OUTCOMES}
    groups["all"] = rows
    out = {}
    for name, rs in groups.items():
        if not rs:
            continue
        out[name] = {"demos": float(len(rs)), "share (%)": 100.0 * len(rs) / len(rows)}
        out[name].update({c: float(np.mean([r[c] for r in rs])) for c in COLUMNS})
    return out


def main(argv=None) -> dict:
    import envs
    from benchmarks.bench_grip import demo_replays

    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--demos", required=True, help="robot-demo dataset of experiments.translate (states=reference)")
    p.add_argument("--env", required=True, help="the env the demos were translated for (relocate-OBJECT)")
    p.add_argument("--offset", type=int, default=30, help="control steps after the hold begins to inspect")
    p.add_argument("--lift", type=float, default=0.02, help="height (m) above its start counted as lifted")
    p.add_argument("--tipped", type=float, default=20.0, help="tilt (deg) at the hold counted as knocked over")
    p.add_argument("--per-demo", action="store_true", help="a row per demo as well")
    args = p.parse_args(argv)
    if args.offset < 0:
        p.error(f"--offset must be >= 0, got {args.offset}")
    require_relocate(args.env, "--env")
    env = envs.make(args.env)
    before, _, mask, held = demo_replays(env, args.demos)
    with np.load(args.demos) as f:
        ref_q = f["qpos"]
    # demo_replays gives the state before each action: the replayed counterpart of ref_q[:, t]
    rows = inspect_demos(env.mj_model, ref_q, before, mask, held, offset=args.offset, lift=args.lift,
                         tipped=args.tipped)
    if not rows:
        raise ValueError(f"{args.demos}: no demo has a fully held step (held >= 1): nothing to inspect")
    if args.per_demo:
        print_rows("demo", {f"{r['demo']} {r['outcome']}": {c: r[c] for c in COLUMNS} for r in rows}, ".1f")
        print()
    table = summarize(rows)
    print_rows("outcome", table, ".1f")
    print(f"({len(rows)} demos with a hold of {mask.shape[0]}; inspected {args.offset} steps after the hold "
          f"begins; lifted: >= {args.lift} m; tipped: > {args.tipped} deg at the hold)")
    print()
    phases = finger_error_by_phase(ref_q, before, mask, held)
    print_rows("finger error (all demos)", phases, ".1f")
    return {"rows": rows, "summary": table, "phases": phases}


if __name__ == "__main__":
    main(sys.argv[1:])
