"""Retargeting speed and quality: batched Gauss-Newton (JAX) against per-frame NLopt SLSQP.

Run from the project root::

    python -m benchmarks.bench_retarget            # full run
    python -m benchmarks.bench_retarget --quick    # smaller SLSQP subsets

Measures, in one run on the same machine:
  * frames/s of the GN solve for 100 sequences x 100 frames (one batched call) and for one
    sequence (sequential), after compilation, best of ``--repeats``;
  * frames/s of the DexMV-style baseline (NLopt LD_SLSQP per frame, warm-started, MuJoCo C
    analytic Jacobians, same objective incl. the temporal term, ftol_abs 1e-6);
  * the mean TSV residual (mm): unweighted mean distance between the scaled human vectors and the
    robot's, over vectors and frames, on the same frames for both solvers;
on synthetic sequences (random smooth robot motions -> robot link "keypoints" + 3 mm noise, with a
wrist trajectory, all 30 joints solved) and on the real 621-frame video track in ../shared
(hand-only; skipped when absent). Also times the end-to-end translation of 100 synthetic demos
(retarget_batch + estimate_actions) after compilation.
"""

from __future__ import annotations

import argparse
import pickle
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from retarget import synthetic
from retarget.baseline import SLSQPRetargeter
from retarget.config import default_config
from retarget.init import initial_q
from retarget.pipeline import estimate_actions, retarget_batch
from retarget.problem import align_to_robot, build_problem, human_targets, robot_keypoint_vectors
from retarget.robots import ADROIT, gymnasium_adroit_model
from retarget.solver import solve_batch

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def tsv_residual_mm(problem, z, targets) -> float:
    """Mean unweighted distance (mm) between robot vectors at ``z [..., nz]`` and the targets."""
    q = problem.space.to_q(jnp.asarray(z, jnp.float32)).reshape(-1, problem.tree.nq)
    v = jax.jit(jax.vmap(lambda qq: robot_keypoint_vectors(problem, qq)))(q)
    t = jnp.asarray(targets.vectors).reshape(v.shape)
    return float(jnp.mean(jnp.linalg.norm(v - t, axis=-1))) * 1e3


def time_gn(problem, targets, z0, mask, solver_cfg, repeats):
    z, info = solve_batch(problem, targets, z0, mask, solver_cfg)  # compile
    jax.block_until_ready(z)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        z, info = solve_batch(problem, targets, z0, mask, solver_cfg)
        jax.block_until_ready(z)
        best = min(best, time.perf_counter() - t0)
    return z, info, best


def time_slsqp(model, problem, targets, z0, num_seq):
    bl = SLSQPRetargeter(model, problem)
    zs, seconds, evals = [], 0.0, []
    for b in range(num_seq):
        tb = jax.tree_util.tree_map(lambda x: np.asarray(x[b]), targets)
        z, info = bl.solve_sequence(tb, np.asarray(z0[b]))
        zs.append(z)
        seconds += info["seconds"]
        evals.append(info["evaluations"].mean())
    return np.stack(zs), seconds, float(np.mean(evals))


def prepare(problem, keypoints, init="heuristic"):
    targets = jax.jit(lambda k: human_targets(problem, k))(keypoints)
    q0 = jax.jit(lambda k: initial_q(problem, k, None, init))(keypoints[:, 0])
    return targets, problem.space.from_q(q0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer SLSQP sequences")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    cfg = default_config()
    model = gymnasium_adroit_model()
    rows = []

    # --- synthetic: 100 x 100 frames, wrist trajectory, 30 joints ---------------------------
    B, T = 100, 100
    problem = build_problem(model, cfg, use_wrist=True)
    z_true = synthetic.random_smooth_z(problem, jax.random.PRNGKey(args.seed), B, T)
    kp = synthetic.robot_keypoints(model, ADROIT, problem.space.to_q(z_true), cfg.scaling)
    kp = kp + 0.003 * jax.random.normal(jax.random.PRNGKey(args.seed + 1), kp.shape)
    targets, z0 = prepare(problem, kp)
    mask = jnp.ones((B, T))
    z_gn, info, t_batch = time_gn(problem, targets, z0, mask, cfg.solver, args.repeats)
    one = jax.tree_util.tree_map(lambda x: x[:1], targets)
    _, _, t_seq = time_gn(problem, one, z0[:1], mask[:1], cfg.solver, args.repeats)
    n_sl = 3 if args.quick else 10
    z_sl, t_sl, ev = time_slsqp(model, problem, targets, z0, n_sl)
    sub = jax.tree_util.tree_map(lambda x: x[:n_sl], targets)
    res_gn_sub = tsv_residual_mm(problem, z_gn[:n_sl], sub)
    res_sl = tsv_residual_mm(problem, z_sl, sub)
    fps_sl = n_sl * T / t_sl
    rows += [
        ("synthetic 100x100, wrist", "GN batched (100 seq)", B * T, B * T / t_batch, tsv_residual_mm(problem, z_gn, targets), res_gn_sub, float(info.iterations.mean())),
        ("synthetic 100x100, wrist", "GN sequential (1 seq)", T, T / t_seq, None, None, None),
        ("synthetic 100x100, wrist", f"SLSQP per frame ({n_sl} seq)", n_sl * T, fps_sl, None, res_sl, ev),
    ]
    speed = {"synthetic": (B * T / t_batch) / fps_sl, "synthetic_seq": (T / t_seq) / fps_sl}

    # --- real video track: 621 frames, hand-only ------------------------------------------------
    track = SHARED / "data" / "real_hand_video" / "human_joint_right.pkl"
    if track.exists():
        with open(track, "rb") as f:
            kp_real = jnp.asarray(np.asarray(pickle.load(f), np.float32))[None]
        prob_h = build_problem(model, cfg, use_wrist=False)
        tg_real, z0_real = prepare(prob_h, kp_real)
        m_real = jnp.ones(kp_real.shape[:2])
        z_r, info_r, t_r = time_gn(prob_h, tg_real, z0_real, m_real, cfg.solver, args.repeats)
        z_rs, t_rs, ev_r = time_slsqp(model, prob_h, tg_real, z0_real, 1)
        n = kp_real.shape[1]
        rows += [
            ("real video 621, hand-only", "GN sequential (1 seq)", n, n / t_r, tsv_residual_mm(prob_h, z_r, tg_real), None, float(info_r.iterations.mean())),
            ("real video 621, hand-only", "SLSQP per frame", n, n / t_rs, tsv_residual_mm(prob_h, z_rs, tg_real), None, ev_r),
        ]
        speed["real_seq"] = (n / t_r) / (n / t_rs)

    # --- DexMV's real mustard example: 122 frames, wrist trajectory, MANO frames ----------------
    mustard = SHARED / "data" / "dexmv_relocate_mustard_example" / "hand_pose"
    if mustard.exists():
        n = len(list(mustard.glob("joints_*.npy")))
        kp_m = np.stack([np.load(mustard / f"joints_{i}.npy") for i in range(1, n + 1)])
        jf_m = np.stack([np.load(mustard / f"results_global_{i}.npy") for i in range(1, n + 1)])
        kp_m, jf_m = align_to_robot(problem, kp_m, jf_m)  # camera frame: no table calibration shipped
        tg_m = jax.jit(lambda k: human_targets(problem, k))(jnp.asarray(kp_m)[None])
        q0_m = jax.jit(lambda k, f: initial_q(problem, k, f, "heuristic"))(jnp.asarray(kp_m[:1]), jnp.asarray(jf_m[:1]))
        z0_m = problem.space.from_q(q0_m)
        m_m = jnp.ones((1, n))
        z_m, info_m, t_m = time_gn(problem, tg_m, z0_m, m_m, cfg.solver, args.repeats)
        z_ms, t_ms, ev_m = time_slsqp(model, problem, tg_m, z0_m, 1)
        rows += [
            ("DexMV mustard 122, wrist", "GN sequential (1 seq)", n, n / t_m, tsv_residual_mm(problem, z_m, tg_m), None, float(info_m.iterations.mean())),
            ("DexMV mustard 122, wrist", "SLSQP per frame", n, n / t_ms, tsv_residual_mm(problem, z_ms, tg_m), None, ev_m),
        ]
        speed["mustard_seq"] = t_ms / t_m

    # --- end to end: 100 synthetic demos (retarget + actions) -----------------------------------
    fps = 25.0
    def e2e():
        q, _ = retarget_batch(model, kp, has_wrist=True, config=cfg)
        a, *_ = estimate_actions(model, q, fps, config=cfg)
        return jax.block_until_ready(a)

    e2e()
    t0 = time.perf_counter()
    actions = e2e()
    t_e2e = time.perf_counter() - t0

    print(f"\nRetargeting benchmark ({jax.devices()[0].platform}, jax {jax.__version__}); best of {args.repeats}")
    print(f"{'data':28s} {'solver':30s} {'frames':>7s} {'frames/s':>10s} {'TSV mm (all)':>13s} {'TSV mm (SLSQP frames)':>22s} {'iters/evals':>11s}")
    fmt = lambda x, p=3: "-" if x is None else f"{x:.{p}f}"
    for data, name, frames, fr, res_all, res_sub, it in rows:
        print(f"{data:28s} {name:30s} {frames:7d} {fr:10.0f} {fmt(res_all):>13s} {fmt(res_sub):>22s} {fmt(it, 1):>11s}")
    print("\nspeed-up over SLSQP: " + ", ".join(f"{k} {v:.1f}x" for k, v in speed.items()))
    print(f"end to end, 100 synthetic demos x {T} frames at {fps:.0f} Hz -> actions {tuple(actions.shape)}: {t_e2e:.2f} s")


if __name__ == "__main__":
    main()
