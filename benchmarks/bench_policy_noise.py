"""How much exploration noise a trained relocate policy's grasp survives.

    python -m benchmarks.bench_policy_noise --obj tomato_soup_can \\
        --policy results/relocate-tomato_soup_can-dapg/policy.npz \\
        --demos runs/relocate-tomato_soup_can-soil-cpu/demos.npz

Runs the policy's mean action plus Gaussian noise of a given per-action log std on the same
episodes (one vmapped batch, seed fixed): no noise, the policy's own log std, and
log(demo action std) + offset for each ``--offsets`` value (what DAPG's BC pre-training starts
from with ``bc.log_std_offset``), floored at -3 as the trainers do. Prints success at the last
step, the fraction of steps with the hand on the object and the mean final lift.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from algos import bc  # noqa: E402
from algos.demos import load_demos  # noqa: E402
from dexmv_jax import pretrained  # noqa: E402
from envs import objects, relocate  # noqa: E402

MIN_LOG_STD = -3.0  # the policy config's floor


def make_noisy_rollout(env, params: dict, episodes: int):
    """Jitted ``(key, log_std [act]) -> (success, contact fraction, lift)``, means over episodes."""

    @jax.jit
    def run(key, log_std):
        k_reset, k_noise = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))

        def body(state, k):
            action = pretrained.mean_action(params, state.obs)
            action = action + jnp.exp(log_std) * jax.random.normal(k, action.shape)
            state = jax.vmap(env.step)(state, action)
            return state, state.metrics["contact"]

        state, contact = jax.lax.scan(body, state, jax.random.split(k_noise, env.horizon))
        m = state.metrics
        return jnp.mean(m["success"]), jnp.mean(contact), jnp.mean(m["lift"])

    return run


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_policy_noise", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--obj", required=True, choices=objects.RELOCATE_OBJECTS)
    p.add_argument("--policy", required=True, help="a policy .npz (DexMV format)")
    p.add_argument("--demos", required=True, help="the robot-demo .npz whose action std sets the noise")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--offsets", type=float, nargs="+", default=[0.0, -0.5, -1.0, -1.5])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    env = relocate.Relocate(relocate.default_config(args.obj))
    params = pretrained.load_dexmv_policy(args.policy)
    if pretrained.observation_size(params) != env.observation_size:
        raise ValueError(f"{args.policy} expects {pretrained.observation_size(params)}-d observations, "
                         f"relocate-{args.obj} gives {env.observation_size}")
    demos = load_demos(args.demos)
    valid = np.asarray(demos.mask) > 0
    actions = jnp.asarray(np.asarray(demos.actions)[valid])
    if actions.shape[-1] != env.action_size:
        raise ValueError(f"{args.demos} has {actions.shape[-1]}-d actions, the env takes {env.action_size}")

    settings = [("none", jnp.full((env.action_size,), -30.0)),
                ("policy's own", jnp.asarray(params["log_std"]))]
    settings += [(f"log(demo std) {o:+.1f}", bc.log_std_from_demos(actions, MIN_LOG_STD, o))
                 for o in args.offsets]
    run = make_noisy_rollout(env, params, args.episodes)
    rows = []
    print(f"relocate-{args.obj}, {args.policy}, {args.episodes} episodes, seed {args.seed}")
    print("| noise | mean log std | success | hand on object (steps) | final lift (cm) |")
    print("|---|---|---|---|---|")
    for name, log_std in settings:
        success, contact, lift = (float(x) for x in run(jax.random.PRNGKey(args.seed), log_std))
        mean_ls = "-" if name == "none" else f"{float(jnp.mean(log_std)):.2f}"
        print(f"| {name} | {mean_ls} | {success:.2f} | {100 * contact:.0f} % | {100 * lift:.1f} |")
        rows.append({"noise": name, "success": success, "contact": contact, "lift": lift})
    return rows


if __name__ == "__main__":
    main()
