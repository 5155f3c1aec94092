"""Pure, jitted, batched Levenberg-Marquardt retargeting solver with box limits.

The generic part is :func:`lm_minimize`: a projected Levenberg-Marquardt for
``min_z f(z)`` subject to ``lower <= z <= upper``, for objectives that return their value,
gradient and Gauss-Newton matrix. Bounds are handled by an active set and projection: a variable
at a bound whose gradient points outwards is frozen for the step, and variables that the step would
carry past a bound stop at it while the others are re-solved for that displacement (two Cholesky
solves per iteration; plain clipping stalls the solve near limits). Iterates never leave the box.
Steps are accepted only if they decrease ``f``; the damping adapts (x ``damping_down`` on
acceptance, x ``damping_up`` on rejection). The iteration budget is fixed; the loop stops early
once converged (under ``vmap`` the batch runs until its slowest member converges, masked).

The retargeting objective of one frame (:func:`frame_objective`) is::

    f(z) = mean_i SmoothL1_delta(|v_i(q) - v*_i|)                      # TSVs (or positions)
         + w_pos |p_palm(q) - p*|^2 + w_rot |R_palm(q) - R*|_F^2       # wrist tracks only
         + alpha |q - q_prev|^2                                          # temporal term
    with q = offset + E z (tendon couplings eliminated),

the SmoothL1 handled by iteratively reweighted least squares (weight ``1/max(d, delta)``), so the
gradient is exact and the Gauss-Newton matrix is positive semi-definite. :func:`solve_sequence`
runs frames in order with ``lax.scan`` (warm start from the previous solution); ``vmap`` it over
sequences (:func:`solve_batch`).
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from retarget.config import SolverConfig
from retarget.kinematics import forward_kinematics, point_jacobians, rotation_jacobian
from retarget.problem import FrameTargets, RetargetProblem


@struct.dataclass
class LMInfo:
    """Outcome of one :func:`lm_minimize` call.

    Attributes:
      objective: ``[]`` final objective value.
      iterations: ``[]`` iterations run.
      converged: ``[]`` whether a tolerance was met within the budget.
      aux: whatever the objective returned as auxiliary output at the solution.
    """

    objective: jax.Array
    iterations: jax.Array
    converged: jax.Array
    aux: dict


@struct.dataclass
class _LMState:
    z: jax.Array
    f: jax.Array
    g: jax.Array
    H: jax.Array
    aux: dict
    damping: jax.Array
    it: jax.Array
    converged: jax.Array


ObjectiveFn = Callable[[jax.Array], tuple[jax.Array, jax.Array, jax.Array, dict]]


def lm_minimize(
    fun: ObjectiveFn,
    z0: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    max_iters: jax.Array | int,
    config: SolverConfig,
) -> tuple[jax.Array, LMInfo]:
    """Minimises ``fun`` over the box ``[lower, upper]`` by projected Levenberg-Marquardt.

    Args:
      fun: ``z [n] -> (f [], grad [n], gauss_newton [n, n], aux)``.
      z0: ``[n]`` start (projected into the box first).
      lower, upper: ``[n]`` bounds; a variable with ``upper <= lower`` is held fixed.
      max_iters: iteration budget (may be traced).
      config: damping schedule and tolerances.

    Returns:
      ``(z [n], LMInfo)``.
    """
    fixed = upper <= lower
    z0 = jnp.clip(z0, lower, upper)
    f0, g0, H0, aux0 = fun(z0)
    state = _LMState(z0, f0, g0, H0, aux0, jnp.asarray(config.damping, z0.dtype), jnp.asarray(0), jnp.asarray(False))

    def active_set(z, g):
        return fixed | ((z <= lower) & (g > 0)) | ((z >= upper) & (g < 0))

    def cond(s: _LMState):
        return (s.it < max_iters) & ~s.converged

    def damped_solve(s: _LMState, free, rhs):
        both = free[:, None] & free[None, :]
        diag = jnp.diagonal(s.H)
        A = jnp.where(both, s.H, 0.0) + jnp.diag(jnp.where(free, s.damping * (diag + 1e-6), 1.0))
        chol = jnp.linalg.cholesky(A)
        return jax.scipy.linalg.cho_solve((chol, True), jnp.where(free, rhs, 0.0))

    def body(s: _LMState):
        # pass 1: free = not at a bound that the gradient pushes against
        free = ~active_set(s.z, s.g)
        dz = damped_solve(s, free, -s.g)
        # pass 2: variables the step would carry past a bound stop there; re-solve the rest
        # for that displacement (plain clipping would spoil the other variables' step)
        z1 = s.z + dz
        hit = free & ((z1 < lower) | (z1 > upper))
        d_hit = jnp.where(hit, jnp.clip(z1, lower, upper) - s.z, 0.0)
        free = free & ~hit
        dz = jnp.where(free, damped_solve(s, free, -s.g - s.H @ d_hit), d_hit)
        z_try = jnp.clip(s.z + dz, lower, upper)
        f_try, g_try, H_try, aux_try = fun(z_try)
        accept = jnp.isfinite(f_try) & (f_try < s.f)
        step = jnp.max(jnp.abs(z_try - s.z))
        predicted = -(s.g @ dz + 0.5 * dz @ (s.H @ dz))  # Gauss-Newton model decrease
        pick = lambda a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(accept, x, y), a, b)
        z, f, g, H, aux = pick((z_try, f_try, g_try, H_try, aux_try), (s.z, s.f, s.g, s.H, s.aux))
        pgrad = jnp.max(jnp.where(active_set(z, g), 0.0, jnp.abs(g)))
        # converged: an accepted step barely helped, or the step / projected gradient vanished, or
        # the Gauss-Newton model (with damping not inflated by rejections) predicts no decrease
        tiny = config.ftol * jnp.abs(s.f) + config.ftol_abs
        converged = (
            (accept & ((s.f - f_try) <= tiny))
            | (accept & (step < config.step_tol))
            | (pgrad < config.grad_tol)
            | ((predicted <= tiny) & (s.damping <= 10.0 * config.damping))
            # a rejected step whose predicted gain is below the float resolution of f
            | (~accept & (predicted <= 8.0 * jnp.finfo(s.f.dtype).eps * jnp.abs(s.f)))
        )
        damping = jnp.where(accept, s.damping * config.damping_down, s.damping * config.damping_up)
        damping = jnp.clip(damping, 1e-9, 1e9)
        return _LMState(z, f, g, H, aux, damping, s.it + 1, converged)

    state = jax.lax.while_loop(cond, body, state)
    return state.z, LMInfo(state.f, state.it, state.converged, state.aux)


def frame_objective(
    problem: RetargetProblem,
    z: jax.Array,
    target: FrameTargets,
    z_prev: jax.Array,
    temporal: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array, dict]:
    """Value, gradient and Gauss-Newton matrix of one frame's retargeting objective.

    Args:
      problem: the robot, joint space and weights.
      z: ``[nz]`` free joint variables.
      target: this frame's targets (``vectors [N, 3]``, ``wrist_pos [3]``, ``wrist_rot [3, 3]``).
      z_prev: ``[nz]`` previous frame's solution.
      temporal: ``[]`` 1.0 to apply the temporal term (0 for the first frame).

    Returns:
      ``(f, grad [nz], gauss_newton [nz, nz], aux)`` with aux ``tsv_error`` (mean unweighted
      vector distance, m), ``tsv_max`` (m), ``wrist_pos_error`` (m), ``wrist_rot_error`` (rad).
    """
    space, tree = problem.space, problem.tree
    q = space.to_q(z)
    fk = forward_kinematics(tree, q)
    # Jacobians only of the points the objective uses, straight into the free variables
    used = problem.jacobian_points
    Jz = jnp.einsum("pkq,qz->pkz", point_jacobians(tree, fk, used), space.E)
    task = np.asarray(problem.task_points)
    task_j = np.asarray([used.index(k) for k in problem.task_points])
    origins = set(problem.origin_points)
    if origins == {-1}:  # absolute positions
        v, Jv = fk.points[task], Jz[task_j]
    elif len(origins) == 1:  # one shared origin (the palm): subtract once
        o = problem.origin_points[0]
        v = fk.points[task] - fk.points[o]
        Jv = Jz[task_j] - Jz[used.index(o)]
    else:
        origin = np.asarray(problem.origin_points)
        has = jnp.asarray(origin >= 0)[:, None]
        origin_j = np.asarray([used.index(k) if k >= 0 else 0 for k in problem.origin_points])
        v = fk.points[task] - jnp.where(has, fk.points[np.maximum(origin, 0)], 0.0)
        Jv = Jz[task_j] - jnp.where(has[:, :, None], Jz[origin_j], 0.0)
    r = v - target.vectors
    d = jnp.sqrt(jnp.sum(r * r, axis=-1))
    delta = problem.huber_delta
    rho = jnp.where(d < delta, 0.5 * d * d / delta, d - 0.5 * delta)
    n = task.shape[0]
    w = 1.0 / (jnp.maximum(d, delta) * n)  # IRLS weight of the mean SmoothL1
    f = jnp.mean(rho)
    Jf = Jv.reshape(3 * n, -1)
    wr = jnp.repeat(w, 3)
    g = Jf.T @ (wr * r.reshape(-1))
    H = Jf.T @ (wr[:, None] * Jf)
    aux = {"tsv_error": jnp.mean(d), "tsv_max": jnp.max(d)}
    if problem.use_wrist:
        dp = fk.points[problem.palm_point] - target.wrist_pos
        Jp = Jz[used.index(problem.palm_point)]
        R = fk.xmat[problem.palm_body]
        dR = (R - target.wrist_rot).reshape(-1)
        JR = jnp.einsum("ijq,qz->ijz", rotation_jacobian(tree, fk, problem.palm_body), space.E).reshape(9, -1)
        wp, wq = problem.wrist_pos_weight, problem.wrist_rot_weight
        f = f + wp * jnp.sum(dp * dp) + wq * jnp.sum(dR * dR)
        g = g + 2.0 * wp * (Jp.T @ dp) + 2.0 * wq * (JR.T @ dR)
        H = H + 2.0 * wp * (Jp.T @ Jp) + 2.0 * wq * (JR.T @ JR)
        fro = jnp.sqrt(jnp.sum(dR * dR))
        aux["wrist_pos_error"] = jnp.sqrt(jnp.sum(dp * dp))
        aux["wrist_rot_error"] = 2.0 * jnp.arcsin(jnp.clip(fro / (2.0 * np.sqrt(2.0)), 0.0, 1.0))
    a = problem.alpha * temporal
    dq = (z - z_prev) @ space.E.T
    f = f + a * jnp.sum(dq * dq)
    g = g + 2.0 * a * (space.E.T @ dq)
    H = H + 2.0 * a * (space.E.T @ space.E)
    return f, g, H, aux


@struct.dataclass
class SolveInfo:
    """Per-frame solver report (leading ``[T]`` or ``[B, T]`` axes).

    Attributes:
      objective: objective value at the solution.
      tsv_error: mean unweighted distance between robot and (scaled) human vectors (m).
      tsv_max: largest such distance (m).
      iterations: LM iterations run.
      converged: a tolerance was met within the budget.
      limit_hits: number of joints at a limit (within 1e-5) at the solution.
      valid: the frame was solved (mask 1); invalid frames hold the previous solution.
      wrist_pos_error: palm-to-wrist distance (m); 0 for hand-only tracks.
      wrist_rot_error: palm-to-wrist rotation angle (rad); 0 for hand-only tracks.
    """

    objective: jax.Array
    tsv_error: jax.Array
    tsv_max: jax.Array
    iterations: jax.Array
    converged: jax.Array
    limit_hits: jax.Array
    valid: jax.Array
    wrist_pos_error: jax.Array
    wrist_rot_error: jax.Array


def solve_sequence(
    problem: RetargetProblem,
    targets: FrameTargets,
    z0: jax.Array,
    mask: jax.Array,
    config: SolverConfig,
    temporal_weight: jax.Array | None = None,
) -> tuple[jax.Array, SolveInfo]:
    """Solves a sequence frame by frame, each warm-started from the previous solution.

    Args:
      problem: robot, joint space and weights.
      targets: per-frame targets with a leading ``[T]`` axis.
      z0: ``[nz]`` start of the first valid frame (the q0 heuristic).
      mask: ``[T]`` 1 for frames to solve; other frames hold the last solution.
      config: solver settings (static).
      temporal_weight: optional ``[T]`` factor on ``alpha`` per frame (default 1): where the
        targets carry no jitter (a held object's stabilised grasp) the temporal term only
        makes the solution lag behind them.

    Returns:
      ``(z [T, nz], SolveInfo)`` with ``[T]`` fields.
    """
    space = problem.space
    z0 = jnp.clip(z0, space.lower, space.upper)

    def step(carry, xs):
        z_prev, started = carry
        target, valid, weight = xs
        budget = jnp.where(started, config.max_iters, config.first_frame_iters)
        fun = functools.partial(
            frame_objective, problem, target=target, z_prev=z_prev, temporal=started.astype(z0.dtype) * weight
        )
        z, info = lm_minimize(lambda zz: fun(zz), z_prev, space.lower, space.upper, budget, config)
        z = jnp.where(valid, z, z_prev)
        q = space.to_q(z)
        hits = jnp.sum((q <= space.q_lower + 1e-5) | (q >= space.q_upper - 1e-5))
        zero = jnp.zeros((), z0.dtype)
        out = SolveInfo(
            objective=jnp.where(valid, info.objective, zero),
            tsv_error=jnp.where(valid, info.aux["tsv_error"], zero),
            tsv_max=jnp.where(valid, info.aux["tsv_max"], zero),
            iterations=jnp.where(valid, info.iterations, 0),
            converged=jnp.where(valid, info.converged, True),
            limit_hits=hits,
            valid=valid,
            wrist_pos_error=jnp.where(valid, info.aux.get("wrist_pos_error", zero), zero),
            wrist_rot_error=jnp.where(valid, info.aux.get("wrist_rot_error", zero), zero),
        )
        return (z, started | valid), (z, out)

    init = (z0, jnp.asarray(False))
    weight = jnp.ones(mask.shape, z0.dtype) if temporal_weight is None else temporal_weight.astype(z0.dtype)
    _, (zs, info) = jax.lax.scan(step, init, (targets, mask.astype(bool), weight))
    return zs, info


@functools.partial(jax.jit, static_argnames=("config",))
def solve_batch(
    problem: RetargetProblem,
    targets: FrameTargets,
    z0: jax.Array,
    mask: jax.Array,
    config: SolverConfig,
    temporal_weight: jax.Array | None = None,
) -> tuple[jax.Array, SolveInfo]:
    """:func:`solve_sequence` vmapped over a leading ``[B]`` axis of targets, z0, mask and
    ``temporal_weight`` (optional ``[B, T]``)."""
    return jax.vmap(solve_sequence, in_axes=(None, 0, 0, 0, None, 0))(problem, targets, z0, mask, config,
                                                                       temporal_weight)
