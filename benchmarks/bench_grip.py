"""How hard do the fingers squeeze the object while it is lifted: policies against demos.

    python -m benchmarks.bench_grip --policy ../shared/reference/dexmv_pretrained/relocate-mustard_bottle.npz \\
        --env relocate-mustard_bottle --demos runs/tr/bottle20.npz

The finger actuators are position servos of gain 1 N m/rad (``force = ctrl - q``), so a
finger's squeeze on a held object is its servo offset ``ctrl - q``: 0 where the set point is
where the finger is, and the torque in N m otherwise. For each source this prints the fraction
of steps (and of episodes) with the object more than ``--lift`` m above its start and, over the
counted steps, the mean ``|ctrl - q|`` of each finger's joints (N m) and the fraction of finger
actions at their bounds. A policy's counted steps are its lifted ones; a dataset's those of its
hold (``held >= 0.5``: the translation's grasp, lifted in the replay or not).

Sources: ``--policy FILE`` (one or more; run directories, policy.npz, checkpoint.npz or DexMV's
released files, read as ``experiments.evaluate`` reads them), run on ``--episodes`` episodes of
its env with its mean action; ``--demos FILE.npz`` (one or more robot-demo datasets of
``experiments.translate``), replayed open loop from each demo's first state in the env named by
``--env``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import load_dataset, print_rows, require_relocate  # noqa: E402
from dexmv_jax import pretrained  # noqa: E402
from experiments import evaluate as evaluate_lib  # noqa: E402

# finger -> its actuators (Adroit's names, as in envs/scene.py)
FINGERS = {"index": "FF", "middle": "MF", "ring": "RF", "little": "LF", "thumb": "TH"}
OBJ_Z = 32  # qpos address of the object's height (its free joint follows the 30 robot joints)


def policy_rollouts(env, params: dict, episodes: int, seed: int):
    """``(qpos [B, T, nq], actions [B, T, nu])``: the state before each mean action."""

    def one(key):
        def body(state, _):
            action = pretrained.mean_action(params, state.obs)
            return env.step(state, action), (state.physics.qpos, action)

        return jax.lax.scan(body, env.reset(key), None, length=env.horizon)[1]

    qpos, actions = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    return np.asarray(qpos), np.asarray(actions)


def demo_replays(env, path: str):
    """``(qpos [N, T, nq], actions [N, T, nu], mask [N, T], held [N, T])`` of a dataset's
    open-loop replay (``qpos``: the state before each action)."""
    from retarget import tracking

    d = load_dataset(path, ("qpos", "qvel", "actions", "mask", "target", "held"))
    if d["actions"].shape[-1] != env.action_size:
        raise ValueError(f"{path}: {d['actions'].shape[-1]} actions per step; the env has {env.action_size}")
    sim = tracking.replay(env, d["qpos"], d["qvel"], d["actions"], d["mask"], d["target"][:, None, :])
    # sim[t] is the state after action t: the state before it is sim[t - 1] (the first: the demo's)
    before = np.concatenate([d["qpos"][:, :1], sim[:, :-1]], 1)
    return before, d["actions"], d["mask"], d["held"]


def grip_table(m, qpos: np.ndarray, actions: np.ndarray, mask: np.ndarray, min_lift: float,
               held: np.ndarray | None = None) -> dict:
    """The row of one source: servo offsets per finger over the counted steps (the lifted
    ones, or ``held >= 0.5`` where ``held [B, T]`` is given)."""
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    ctrl = 0.5 * (lo + hi) + actions * 0.5 * (hi - lo)
    joints = m.actuator_trnid[:, 0]
    q = qpos[..., m.jnt_qposadr[joints]]
    lifted = (qpos[..., OBJ_Z] - qpos[:, :1, OBJ_Z] > min_lift) & (mask > 0)
    counted = lifted if held is None else (held >= 0.5) & (mask > 0)
    names = [m.actuator(a).name for a in range(m.nu)]
    row = {"lifted steps": float(lifted.sum() / max((mask > 0).sum(), 1)),
           "episodes lifting": float(lifted.any(1).mean()),
           "counted steps": float(counted.sum() / max((mask > 0).sum(), 1))}
    finger_acts = []
    for finger, prefix in FINGERS.items():
        acts = [a for a, n in enumerate(names) if n.startswith(f"A_{prefix}J")]
        finger_acts += acts
        off = np.abs(ctrl[..., acts] - q[..., acts])[counted]
        row[f"{finger} |ctrl-q|"] = float(off.mean()) if off.size else float("nan")
    at_bound = np.abs(actions[..., finger_acts])[counted] >= 0.99
    row["finger actions at bound"] = float(at_bound.mean()) if at_bound.size else float("nan")
    return row


def main(argv=None) -> dict:
    import envs

    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_grip", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", nargs="*", default=[], help="policies (their mean action)")
    p.add_argument("--demos", nargs="*", default=[], help="robot-demo datasets (open-loop replay)")
    p.add_argument("--env", help="env of the demos, and of policy files that name none")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lift", type=float, default=0.02, help="height (m) above its start counted as lifted")
    args = p.parse_args(argv)
    if not args.policy and not args.demos:
        p.error("give at least one --policy or --demos")
    if args.demos and not args.env:
        p.error("--demos needs --env (the env the demos were translated for)")
    rows = {}
    for path in args.policy:
        params, name, env = evaluate_lib.resolve_policy(path, None, args.env)
        require_relocate(name, path)
        q, a = policy_rollouts(env, params, args.episodes, args.seed)
        rows[f"policy {path}"] = grip_table(env.mj_model, q, a, np.ones(a.shape[:2]), args.lift)
    if args.demos:
        require_relocate(args.env, "--env")
        env = envs.make(args.env)
        for path in args.demos:
            q, a, mask, held = demo_replays(env, path)
            rows[f"demos {path}"] = grip_table(env.mj_model, q, a, mask, args.lift, held)
    print_rows("source", rows)
    print(f"(policies: {args.episodes} deterministic episodes, seed {args.seed}, counting the steps with "
          f"the object > {args.lift} m up; demos: open-loop replay, counting the hold's steps; offsets in N m)")
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
