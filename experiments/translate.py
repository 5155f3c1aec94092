"""Human demos -> robot demos for a task env (DexMV's demonstration translation).

::

    python -m experiments.translate --task relocate --obj mug --source synthetic --out mug.npz
    python -m experiments.translate --task relocate --obj mustard_bottle \\
        --source ../shared/data/dexmv_relocate_mustard_example --out mustard_real.npz
    python -m experiments.translate --task relocate --obj mug --source synthetic --num 20 \\
        --objective fingertip retarget.alpha=0 --out ablation.npz

Pipeline: human demos (synthetic generator, or a DexMV-format directory, cleaned and brought into
the table frame) -> TSV retargeting (batched Gauss-Newton) -> minimum-jerk spline at 100 Hz ->
inverse dynamics -> normalised actions; object poses interpolated to 100 Hz; the relocate target
is the hindsight goal (last object position). Observations and rewards are the env's own,
computed on the demo states. Demos longer than the env horizon keep their last ``horizon``
control steps (the grasp and carry; the hand's approach from rest is what gets cut).

The summary reports the mean TSV residual (mm, unweighted mean distance between scaled human
and robot TSVs), joint-limit hits, clipped actions, and open-loop replay of the actions in the
env (finger-joint RMSE, arm position error, lift rate), plus the hold-phase fingertip contact
check against the object's collision geometry.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

DATASET_VERSION = 1


@dataclasses.dataclass(frozen=True)
class TranslateConfig:
    """Translation settings (retargeting, actions and the horizon rule)."""

    retarget: Any = None  # retarget.config.RetargetConfig (filled by default_config)
    horizon_rule: str = "tail"  # "tail": keep the last horizon steps; "head": the first
    skip_first: int = 10  # DexMV: the first frames of real captures are badly estimated


def default_config(objective: str = "vector") -> TranslateConfig:
    from retarget import config as rcfg

    return TranslateConfig(retarget=dataclasses.replace(rcfg.default_config(), objective=objective))


# ----------------------------------------------------------------------------- human side


def human_demos(task: str, obj: str, source: str, num: int, noise: str, seed: int):
    """``HumanDemo`` batch in the table frame from the generator or a DexMV directory."""
    from dexmv_jax import human

    if source == "synthetic":
        return human.generate(task, obj, num, jax.random.PRNGKey(seed), noise=noise)
    path = Path(source)
    if not path.is_dir():
        raise FileNotFoundError(
            f"demo source {source!r} is neither 'synthetic', a robot-demo .npz, nor a directory")
    demo = human.load_dexmv_dir(path)
    if demo.object_name != obj:
        raise ValueError(f"{path} holds a {demo.object_name!r} demo, not {obj!r}")
    demo = human.smooth(human.fill_missing(demo))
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


# ----------------------------------------------------------------------------- translation


def translate(task: str, obj: str, source: str, *, env=None, num: int = 100, noise: str = "2cam_post",
              objective: str = "vector", seed: int = 0, cfg: TranslateConfig | None = None,
              human_batch=None) -> tuple[dict, dict]:
    """Translates human demos into a robot-demo dataset for ``<task>-<obj>``.

    Returns:
      ``(dataset, summary)``: ``dataset`` has ``observations [N, H, obs]``, ``actions [N, H, 30]``,
      ``rewards [N, H]``, ``qpos [N, H, nq]``, ``qvel [N, H, nv]``, ``target [N, 3]``,
      ``mask [N, H]`` and ``version``; ``summary`` the report described in the module docstring.
    """
    import envs
    from retarget import pipeline

    if task != "relocate":
        raise ValueError(f"translation is implemented for relocate; got task {task!r}")
    env = env if env is not None else envs.make(f"{task}-{obj}")
    cfg = cfg or default_config(objective)
    demos = human_batch if human_batch is not None else human_demos(task, obj, source, num, noise, seed)
    m = env.mj_model
    t0 = time.perf_counter()
    kp = np.asarray(demos.keypoints)
    mask = np.asarray(demos.mask, np.float32) * np.asarray(demos.object_mask, np.float32)
    jf = None if demos.joint_frames is None else np.asarray(demos.joint_frames)
    q, solve_info = pipeline.retarget_batch(m, kp, has_wrist=True, joint_frames=jf, mask=mask,
                                            config=cfg.retarget)
    q = np.asarray(q)
    t_retarget = time.perf_counter() - t0
    base = np.asarray(m.qpos0, np.float32)
    actions, qpos, qvel, qacc, ainfo = pipeline.estimate_actions(env.unwrapped.mjx_compatible_model(), q, demos.fps, mask=mask,
                                                                 base_qpos=base, config=cfg.retarget)
    actions, qpos, qvel = (np.array(x) for x in (actions, qpos, qvel))
    valid = np.asarray(ainfo.mask)
    times = np.asarray(ainfo.time)
    N, M = actions.shape[:2]
    obj_adr = m.jnt_qposadr[m.joint("object_joint").id]
    obj_dof = m.jnt_dofadr[m.joint("object_joint").id]
    object_pose = np.asarray(demos.object_pose)
    targets = np.asarray(_hindsight(demos))
    for i in range(N):
        qpos[i, :, obj_adr:obj_adr + 7] = _interp_object(object_pose[i][mask[i] > 0], demos.fps, times)
        # object velocity by finite differences of the interpolated positions
        qvel[i, :, obj_dof:obj_dof + 3] = np.gradient(qpos[i, :, obj_adr:obj_adr + 3], times, axis=0)
        qvel[i, :, obj_dof + 3:obj_dof + 6] = 0.0
    # horizon rule
    H = env.horizon
    lengths = valid.sum(1).astype(int)
    out_q = np.zeros((N, H, m.nq), np.float32)
    out_v = np.zeros((N, H, m.nv), np.float32)
    out_a = np.zeros((N, H, actions.shape[-1]), np.float32)
    out_mask = np.zeros((N, H), np.float32)
    for i in range(N):
        L = lengths[i]
        start = max(0, L - H) if cfg.horizon_rule == "tail" else 0
        stop = min(L, start + H)
        n = stop - start
        out_q[i, :n], out_v[i, :n], out_a[i, :n] = qpos[i, start:stop], qvel[i, start:stop], actions[i, start:stop]
        out_mask[i, :n] = 1.0
        if n < H:  # pad by holding the last state (masked out)
            out_q[i, n:], out_v[i, n:], out_a[i, n:] = out_q[i, n - 1], 0.0, out_a[i, n - 1]
    obs, rewards = demo_observations(env, out_q, out_v, targets)
    dataset = {
        "observations": obs, "actions": out_a, "rewards": rewards * out_mask, "qpos": out_q, "qvel": out_v,
        "target": targets.astype(np.float32), "mask": out_mask, "version": np.asarray(DATASET_VERSION),
        "fps": np.asarray(demos.fps), "source": np.asarray(str(demos.source)),
    }
    summary = {
        "num_demos": int(N), "control_steps": int(out_mask.sum()),
        "tsv_residual_mm": 1000.0 * float(np.asarray(solve_info.tsv_error)[mask > 0].mean()),
        "limit_hit_fraction": float(np.mean(np.asarray(solve_info.limit_hits)[mask > 0] > 0)),
        "clipped_action_fraction": float(ainfo.clip_fraction),
        "retarget_seconds": t_retarget, "total_seconds": time.perf_counter() - t0,
    }
    summary.update(replay_report(env, dataset))
    summary.update(contact_report(env, obj, dataset, demos.object_scale))
    return dataset, summary


def _hindsight(demos) -> jax.Array:
    from dexmv_jax import human

    return human.hindsight_goal(demos.replace(mask=demos.mask * demos.object_mask))


def demo_observations(env, qpos: np.ndarray, qvel: np.ndarray, targets: np.ndarray):
    """The env's observations and rewards on demo states ``qpos [N, H, nq]``."""
    N, H, _ = qpos.shape
    mocap = np.broadcast_to(targets[:, None, None, :], (N, H, 1, 3))

    @jax.jit
    def obs_reward(q, v, mp):
        state = env.reset_to(jax.random.PRNGKey(0), q, v, mp)
        reward, _ = env.evaluate(state.physics, state.info)
        return state.obs, reward

    f = jax.vmap(obs_reward)
    obs, rew = f(qpos.reshape(N * H, -1), qvel.reshape(N * H, -1), mocap.reshape(N * H, 1, 3))
    return np.asarray(obs).reshape(N, H, -1), np.asarray(rew).reshape(N, H)


def replay_report(env, dataset: dict) -> dict:
    """Open-loop replay of the estimated actions from each demo's first state."""
    q, a, mask, target = (dataset[k] for k in ("qpos", "actions", "mask", "target"))

    @jax.jit
    def replay(q0, v0, target, actions):
        state = env.reset_to(jax.random.PRNGKey(0), q0, v0, target[None])

        def body(state, act):
            state = env.step(state, act)
            return state, state.physics.qpos

        return jax.lax.scan(body, state, actions)[1]

    sim_q = np.asarray(jax.vmap(replay)(q[:, 0], dataset["qvel"][:, 0], target, a))
    # sim_q[t] is the state after action t: compare with the demo state t + 1
    ref, sim, m = q[:, 1:], sim_q[:, :-1], mask[:, 1:] > 0
    finger = np.sqrt(((sim[..., 6:30] - ref[..., 6:30]) ** 2)[m].mean())
    arm = np.abs(sim[..., :3] - ref[..., :3])[m].max(-1).mean()
    z0 = q[:, 0, 32]
    lifted = (np.where(m, sim[..., 32], -np.inf).max(1) - z0) >= 0.02
    return {"replay_finger_rmse_rad": float(finger), "replay_arm_error_m": float(arm),
            "replay_lift_fraction": float(lifted.mean())}


def contact_report(env, obj: str, dataset: dict, object_scale: float) -> dict:
    """Hold-phase fingertips against the object's collision geometry (demo states).

    The hold phase is every state where the demo's object is more than 2 cm above its start.
    Passes when at least 3 fingertips including the thumb are within 1 cm of the surface and
    none is more than 5 mm inside it.
    """
    import mujoco
    from envs import objects, scene

    m = env.mj_model
    d = mujoco.MjData(m)
    sites = [m.site(s).id for s in scene.FINGERTIP_SITES]
    body = m.body("object").id
    prims = objects.collision_primitives(obj, scale=env.cfg.object_scale)
    q, mask = dataset["qpos"], dataset["mask"]
    ok_frames, inside_max, n_hold = [], 0.0, 0
    for i in range(q.shape[0]):
        z0 = q[i, 0, 32]
        for t in np.flatnonzero((mask[i] > 0) & (q[i, :, 32] > z0 + 0.02))[::5]:
            d.qpos[:] = q[i, t]
            mujoco.mj_kinematics(m, d)
            R = d.xmat[body].reshape(3, 3)
            local = (np.stack([d.site_xpos[s] for s in sites]) - d.xpos[body]) @ R
            sdf = objects.primitive_sdf(local, prims)
            near = sdf < 0.01
            ok_frames.append(bool(near[0] and near.sum() >= 3 and sdf.min() > -0.005))
            inside_max = max(inside_max, float(-sdf.min()))
            n_hold += 1
    return {"hold_frames_checked": n_hold,
            "hold_contact_pass_fraction": float(np.mean(ok_frames)) if ok_frames else 0.0,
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
        ("demos", f"{summary['num_demos']}"),
        ("mean TSV residual (mm)", f"{summary['tsv_residual_mm']:.1f}"),
        ("frames with a joint at a limit", f"{100 * summary['limit_hit_fraction']:.1f} %"),
        ("clipped actions", f"{100 * summary['clipped_action_fraction']:.2f} %"),
        ("replay finger RMSE (rad)", f"{summary['replay_finger_rmse_rad']:.3f}"),
        ("replay arm error (m)", f"{summary['replay_arm_error_m']:.4f}"),
        ("replay lifts object >= 2 cm", f"{100 * summary['replay_lift_fraction']:.0f} %"),
        ("hold frames passing the fingertip check", f"{100 * summary['hold_contact_pass_fraction']:.0f} %"),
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
    p.add_argument("--task", default="relocate", choices=["relocate"])
    p.add_argument("--obj", required=True)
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
