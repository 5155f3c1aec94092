"""DAPG: TRPO whose gradient also raises the log-likelihood of the demo (s, a) pairs.

The demo pairs join the policy samples with the constant advantage lambda0 * lambda1^k
(k = iteration), and both are scaled by ``adv_w``; optionally the policy is first trained by
behaviour cloning on the same demos.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from algos import bc, common
from algos.config import DAPGTrainConfig
from algos.demos import FlatDemos


def dapg_term(cfg: DAPGTrainConfig, demos: FlatDemos) -> common.Term:
    demo_obs = jnp.asarray(demos.obs)
    demo_actions = jnp.asarray(demos.actions)

    def apply(aux, key, traj, advantages, iteration, hparams):
        del key, traj
        weight = common.demo_weight(hparams, "dapg", iteration)
        out = common.with_demo_samples(advantages, demo_obs, demo_actions, weight, hparams["dapg.adv_w"])
        return aux, out, {"dapg/demo_weight": weight}

    # With trpo.normalize the pre-training fits in the same normalised coordinates as the
    # steps after it (the reference's BC sets the transformations DAPG then keeps).
    bc_cfg = dataclasses.replace(cfg.bc, normalize=cfg.bc.normalize or cfg.trpo.normalize)

    def prepare_policy(key, policy_params):
        if not cfg.dapg.bc_init:
            return policy_params
        return bc.pretrain(key, policy_params, demo_obs, demo_actions, bc_cfg, cfg.policy.min_log_std)

    return common.Term(
        init=lambda key: (),
        apply=apply,
        prepare_policy=prepare_policy,
        hparams={f"dapg.{k}": getattr(cfg.dapg, k) for k in ("lambda0", "lambda1", "adv_w")},
    )

