"""What a relocate physics step costs once the hand holds the object, by noslip setting.

    python -m benchmarks.bench_contact_cost --obj mug \\
        --policy results/relocate-mug-dapg-envreplay-norm-s1-450/policy.npz

Training slows down as a policy learns to grasp: random actions (bench_env, bench_train)
rarely touch the object, a carrying hand keeps a dozen contacts. This runs the policy's mean
action on ``--episodes`` episodes, takes the physics state at each of ``--at`` env steps
(reaching, grasping, carrying), and times native MuJoCo (``mj_step``, one thread, the env's
solver settings) from each state holding that step's control, for every ``--noslip`` value.
Each cell is the best of ``--repeats`` runs of ``--steps`` physics steps per episode, the
settings interleaved within each repeat. The
``x`` columns are the cost of a step against the same states with the noslip solver off.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from dexmv_jax import pretrained  # noqa: E402
from envs import objects, relocate  # noqa: E402


def policy_states(env, params: dict, episodes: int, at: list[int], seed: int) -> dict[str, np.ndarray]:
    """Physics states and controls at env steps ``at``: arrays ``[len(at), episodes, ..]``."""

    @jax.jit
    def run(key):
        state = jax.vmap(env.reset)(jax.random.split(key, episodes))

        def body(state, _):
            action = pretrained.mean_action(params, state.obs)
            p = state.physics
            snap = {"qpos": p.qpos, "qvel": p.qvel, "mocap_pos": p.mocap_pos,
                    "mocap_quat": p.mocap_quat, "ctrl": env.action_to_ctrl(action)}
            return jax.vmap(env.step)(state, action), snap

        return jax.lax.scan(body, state, None, length=max(at) + 1)[1]

    snaps = run(jax.random.PRNGKey(seed))
    return {k: np.asarray(v)[np.asarray(at)] for k, v in snaps.items()}


def time_steps(model: mujoco.MjModel, states: dict[str, np.ndarray], steps: int) -> tuple[float, int]:
    """Seconds for ``steps`` physics steps from each of ``states`` (``[episodes, ..]`` arrays),
    and the contacts at the end summed over the episodes."""
    data = mujoco.MjData(model)
    elapsed, ncon = 0.0, 0
    for i in range(states["qpos"].shape[0]):
        mujoco.mj_resetData(model, data)
        for k, v in states.items():
            getattr(data, k)[:] = v[i]
        mujoco.mj_forward(model, data)
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        elapsed += time.perf_counter() - t0
        ncon += data.ncon
    return elapsed, ncon


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_contact_cost", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--obj", required=True, choices=objects.RELOCATE_OBJECTS)
    p.add_argument("--policy", required=True, help="a policy .npz (DexMV format)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--at", type=int, nargs="+", default=[0, 50, 100, 200, 300],
                   help="env steps of the episode to take states at")
    p.add_argument("--noslip", type=int, nargs="+", default=[20, 5, 1, 0],
                   help="noslip iterations to time (the env's default is DexMV's 20)")
    p.add_argument("--steps", type=int, default=50, help="physics steps timed per state")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if 0 not in args.noslip:
        p.error("--noslip must include 0 (the reference of the x columns)")

    env = relocate.Relocate(relocate.default_config(args.obj))
    params = pretrained.load_dexmv_policy(args.policy)
    if pretrained.observation_size(params) != env.observation_size:
        raise ValueError(f"{args.policy} expects {pretrained.observation_size(params)}-d observations, "
                         f"relocate-{args.obj} gives {env.observation_size}")
    if min(args.at) < 0 or max(args.at) >= env.horizon:
        raise ValueError(f"--at steps must lie in [0, {env.horizon}), got {args.at}")
    states = policy_states(env, params, args.episodes, args.at, args.seed)
    model = env.mj_model
    opt = model.opt
    print(f"relocate-{args.obj}, {args.policy}, {args.episodes} episodes, seed {args.seed}; "
          f"solver {mujoco.mjtSolver(opt.solver).name}, cone {mujoco.mjtCone(opt.cone).name}, "
          f"iterations {opt.iterations}, one thread, physics steps/s")
    print("| env step | contacts after the timed steps | " + " | ".join(f"noslip {n}" for n in args.noslip)
          + " | " + " | ".join(f"noslip {n} x" for n in args.noslip if n) + " |")
    print("|---" * (2 + len(args.noslip) + sum(1 for n in args.noslip if n)) + "|")
    rows = []
    default_noslip = opt.noslip_iterations
    try:
        for j, t in enumerate(args.at):
            at_t = {k: v[j] for k, v in states.items()}
            # The settings are interleaved within each repeat, so load from other jobs hits
            # them alike; each keeps its best repeat.
            best, ncon = {n: np.inf for n in args.noslip}, 0
            for _ in range(args.repeats):
                for n in args.noslip:
                    opt.noslip_iterations = n
                    elapsed, c = time_steps(model, at_t, args.steps)
                    best[n] = min(best[n], elapsed)
                    ncon = c if n == 0 else ncon
            rate = {n: args.episodes * args.steps / best[n] for n in args.noslip}
            ncon = ncon / args.episodes
            cost = {n: rate[0] / rate[n] for n in args.noslip if n}
            print(f"| {t} | {ncon:.1f} | " + " | ".join(f"{rate[n]:,.0f}" for n in args.noslip)
                  + " | " + " | ".join(f"{cost[n]:.2f}" for n in cost) + " |")
            rows.append({"step": t, "contacts": ncon, "rate": rate, "cost": cost})
    finally:
        opt.noslip_iterations = default_noslip
    return rows


if __name__ == "__main__":
    main()
