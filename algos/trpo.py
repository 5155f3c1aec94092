"""The natural-gradient (TRPO) step shared by TRPO, DAPG, SOIL and GAIL+, as an optax-like pair
of pure functions::

    ng = natural_gradient(networks.policy_apply)
    ng_state = ng.init(params)
    batch = make_policy_batch(networks.policy_apply, params, obs, actions, weights, num_policy)
    params, ng_state, info = ng.update(params, ng_state, batch, max_kl=0.01, damping=1e-4)

One step maximises the importance-weighted surrogate ``sum_i w_i pi(a_i|s_i) / pi_old(a_i|s_i)``
within a mean-KL trust region measured on the policy's own samples:

1. g = grad of the surrogate at the old parameters;
2. s = F^-1 g by conjugate gradient, with F the analytic Fisher of the Gaussian policy (the
   Hessian of the mean KL) plus damping;
3. full step = s / sqrt(0.5 s^T F s / max_kl);
4. backtracking: halve until the surrogate gain is positive and at least ``accept_ratio`` of
   the linear prediction, and the KL is below ``kl_tolerance * max_kl``; otherwise no step.

Extra terms enter through the samples and their weights: DAPG and SOIL append demo samples with
weight lambda0 * lambda1^k, GAIL+ adds a discriminator score to the policy samples' weights.
The line search evaluates the same surrogate whose gradient gives the direction (policy and
extra samples), so the gain and its linear prediction are in the same units. (The reference
evaluates the gain on policy samples only, with a differently scaled prediction, which makes
its ratio test a sign test; see algos/README.md.)
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree

from algos import networks

ApplyFn = Callable[[dict, jax.Array], tuple[jax.Array, jax.Array]]


@struct.dataclass
class CGInfo:
    """Conjugate-gradient diagnostics."""

    residual: jax.Array  # ||b - A x||
    iterations: jax.Array  # iterations run
    converged: jax.Array  # residual^2 fell below the tolerance


def conjugate_gradient(
    matvec: Callable[[jax.Array], jax.Array],
    b: jax.Array,
    iters: int = 10,
    tol: float = 1e-10,
) -> tuple[jax.Array, CGInfo]:
    """Solves A x = b for symmetric positive definite A, from x0 = 0 (mjrl's ``cg_solve``).

    Args:
      matvec: ``v [n] -> A v [n]``.
      b: ``[n]`` right-hand side.
      iters: static maximum number of iterations.
      tol: stop when the squared residual norm falls below it.

    Returns:
      x ``[n]`` and a :class:`CGInfo`.
    """

    def body(_, carry):
        x, r, p, rr, n = carry
        active = rr >= tol
        z = matvec(p)
        pz = jnp.vdot(p, z)
        alpha = jnp.where(active & (pz != 0), rr / jnp.where(pz == 0, 1.0, pz), 0.0)
        x = x + alpha * p
        r_new = r - alpha * z
        rr_new = jnp.vdot(r_new, r_new)
        beta = jnp.where(active & (rr > 0), rr_new / jnp.where(rr > 0, rr, 1.0), 0.0)
        p = jnp.where(active, r_new + beta * p, p)
        r = jnp.where(active, r_new, r)
        rr = jnp.where(active, rr_new, rr)
        return x, r, p, rr, n + active.astype(jnp.int32)

    rr0 = jnp.vdot(b, b)
    init = (jnp.zeros_like(b), b, b, rr0, jnp.zeros((), jnp.int32))
    x, _, _, rr, n = jax.lax.fori_loop(0, iters, body, init)
    return x, CGInfo(residual=jnp.sqrt(rr), iterations=n, converged=rr < tol)


@struct.dataclass
class PolicyBatch:
    """The samples of one natural-gradient step.

    Rows ``[:num_policy]`` are the policy's own samples (they define the trust region);
    further rows are extra samples such as demos.

    Attributes:
      obs: ``[M, obs]``.
      actions: ``[M, act]``.
      weights: ``[M]`` surrogate weights (scaled advantages, already divided by the number of
        policy samples).
      old_log_prob: ``[M]`` log pi_old(a|s).
      old_mean: ``[num_policy, act]`` the old policy's means on the policy samples.
      old_log_std: ``[act]``.
      num_policy: static number of policy samples.
    """

    obs: jax.Array
    actions: jax.Array
    weights: jax.Array
    old_log_prob: jax.Array
    old_mean: jax.Array
    old_log_std: jax.Array
    num_policy: int = struct.field(pytree_node=False)


def make_policy_batch(
    apply_fn: ApplyFn,
    params: dict,
    obs: jax.Array,
    actions: jax.Array,
    weights: jax.Array,
    num_policy: int,
) -> PolicyBatch:
    """Evaluates the old policy on the samples (see :class:`PolicyBatch` for shapes)."""
    mean, log_std = apply_fn(params, obs)
    return PolicyBatch(
        obs=obs,
        actions=actions,
        weights=weights,
        old_log_prob=networks.gaussian_log_prob(mean, log_std, actions),
        old_mean=mean[:num_policy],
        old_log_std=log_std,
        num_policy=num_policy,
    )


def surrogate(apply_fn: ApplyFn, params: dict, batch: PolicyBatch) -> jax.Array:
    """``sum_i w_i exp(log pi(a_i|s_i) - log pi_old(a_i|s_i))``."""
    mean, log_std = apply_fn(params, batch.obs)
    ratio = jnp.exp(networks.gaussian_log_prob(mean, log_std, batch.actions) - batch.old_log_prob)
    return jnp.sum(batch.weights * ratio)


def mean_kl(apply_fn: ApplyFn, params: dict, batch: PolicyBatch) -> jax.Array:
    """Mean KL(pi_old || pi) over the policy samples."""
    mean, log_std = apply_fn(params, batch.obs[: batch.num_policy])
    return jnp.mean(networks.gaussian_kl(batch.old_mean, batch.old_log_std, mean, log_std))


def fisher_operator(
    apply_fn: ApplyFn, params: dict, obs: jax.Array, damping: float | jax.Array = 0.0
) -> Callable[[dict], dict]:
    """``v -> (F + damping I) v`` with F the Hessian of the mean Gaussian KL at ``params``.

    For a Gaussian with a state-independent log std, F = mean_s J_mu^T diag(1/sigma^2) J_mu on
    the mean's parameters plus 2 I on the log std, so a Jacobian-vector product and its
    transpose give F v exactly, without second derivatives. The policy is linearised once, so
    repeated products (conjugate gradient) do not recompute the forward pass.

    Args:
      apply_fn: ``(params, obs) -> (mean [N, act], log_std [act])``.
      params: policy parameters (pytree).
      obs: ``[N, obs]`` states the KL is averaged over.
      damping: added multiple of v.
    """
    (_, log_std), jvp = jax.linearize(lambda p: apply_fn(p, obs), params)
    vjp = jax.linear_transpose(jvp, params)
    scale = jnp.exp(-2.0 * log_std) / obs.shape[0]

    def fvp(v: dict) -> dict:
        dmean, dlog_std = jvp(v)
        (fv,) = vjp((dmean * scale, 2.0 * dlog_std))
        return jax.tree.map(lambda a, b: a + damping * b, fv, v)

    return fvp


def fisher_vector_product(
    apply_fn: ApplyFn, params: dict, obs: jax.Array, v: dict, damping: float | jax.Array = 0.0
) -> dict:
    """(F + damping I) v for one tangent ``v`` (see :func:`fisher_operator`)."""
    return fisher_operator(apply_fn, params, obs, damping)(v)


@struct.dataclass
class NaturalGradientState:
    count: jax.Array  # steps taken


@struct.dataclass
class StepInfo:
    """Diagnostics of one natural-gradient step (all scalars)."""

    kl: jax.Array  # mean KL of the accepted step (0 when rejected)
    gain: jax.Array  # surrogate improvement of the accepted step
    expected_gain: jax.Array  # linear prediction g . step for the full step
    step_fraction: jax.Array  # 0.5^k of the accepted step, 0 when none was accepted
    evaluations: jax.Array  # step sizes tried by the line search
    grad_norm: jax.Array
    cg: CGInfo


class NaturalGradient(NamedTuple):
    """An optax-like pair: ``init(params)`` and ``update(params, state, batch, ...)``."""

    init: Callable[[dict], NaturalGradientState]
    update: Callable[..., tuple[dict, NaturalGradientState, StepInfo]]


def natural_gradient(
    apply_fn: ApplyFn,
    *,
    cg_iters: int = 10,
    cg_tol: float = 1e-10,
    backtracks: int = 10,
    accept_ratio: float = 0.1,
    kl_tolerance: float = 1.5,
) -> NaturalGradient:
    """The TRPO step (see the module docstring); static settings here, sweepable ones per call."""

    def init(params: dict) -> NaturalGradientState:
        del params
        return NaturalGradientState(count=jnp.zeros((), jnp.int32))

    def update(
        params: dict,
        state: NaturalGradientState,
        batch: PolicyBatch,
        max_kl: float | jax.Array = 0.01,
        damping: float | jax.Array = 1e-4,
    ) -> tuple[dict, NaturalGradientState, StepInfo]:
        flat, unravel = ravel_pytree(params)
        kl_obs = batch.obs[: batch.num_policy]
        objective = lambda f: surrogate(apply_fn, unravel(f), batch)  # noqa: E731

        fisher = fisher_operator(apply_fn, params, kl_obs, damping)

        def fvp(v):
            return ravel_pytree(fisher(unravel(v)))[0]

        obj0, g = jax.value_and_grad(objective)(flat)
        s, cg_info = conjugate_gradient(fvp, g, cg_iters, cg_tol)
        shs = 0.5 * jnp.vdot(s, fvp(s))
        # A zero gradient gives s = 0; the guard keeps the step at 0 instead of 0/0.
        lm = jnp.sqrt(jnp.maximum(shs, 1e-30) / max_kl)
        full_step = s / lm
        expected = jnp.vdot(g, full_step)

        def evaluate(k):
            frac = 0.5 ** k.astype(flat.dtype)
            cand = flat + frac * full_step
            gain = objective(cand) - obj0
            kl = mean_kl(apply_fn, unravel(cand), batch)
            ok = (gain > 0) & (gain > accept_ratio * frac * expected) & (kl <= kl_tolerance * max_kl)
            return ok, frac, gain, kl

        def cond(c):
            k, ok = c[0], c[1]
            return (k < backtracks) & ~ok

        def body(c):
            k = c[0]
            ok, frac, gain, kl = evaluate(k)
            return k + 1, ok, frac, gain, kl

        zero = jnp.zeros((), flat.dtype)
        k, ok, frac, gain, kl = jax.lax.while_loop(
            cond, body, (jnp.zeros((), jnp.int32), jnp.zeros((), bool), zero, zero, zero)
        )
        frac = jnp.where(ok, frac, 0.0)
        new_params = unravel(flat + frac * full_step)
        info = StepInfo(
            kl=jnp.where(ok, kl, 0.0),
            gain=jnp.where(ok, gain, 0.0),
            expected_gain=expected,
            step_fraction=frac,
            evaluations=k,
            grad_norm=jnp.linalg.norm(g),
            cg=cg_info,
        )
        return new_params, NaturalGradientState(count=state.count + 1), info

    return NaturalGradient(init=init, update=update)
