"""Frozen configs of the trainers, with DexMV's defaults (algos/README.md gives the sources).

``default_config(algo)`` returns the config of one algorithm; every field can be changed with the
project's one override syntax::

    cfg = apply_overrides(default_config("dapg"), ["num_traj=50", "dapg.lambda0=0.2"])

Each algorithm has its own config class, so a key of another algorithm (``soil.steps`` in a
``dapg`` config) is an error listing the valid keys instead of a silently unused field.

Where the reference is ambiguous or where this implementation departs from it, the field's
comment says so.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Union

ALGOS = ("trpo", "dapg", "soil", "gail", "bc")


@dataclass(frozen=True)
class PolicyConfig:
    """Gaussian MLP policy with a state-independent log std (mjrl ``MLP``)."""

    hidden: tuple[int, ...] = (32, 32)  # DexMV configs; mjrl's default is (64, 64)
    init_log_std: float = 0.0
    min_log_std: float = -3.0  # floor re-applied after every update
    last_layer_scale: float = 0.01  # PyTorch-default init, last layer (weights and bias) x 0.01


@dataclass(frozen=True)
class ValueConfig:
    """MLP baseline on clip(obs, +-10)/10 plus (t/1000)^1..4, fit to discounted returns."""

    hidden: tuple[int, ...] = (128, 128)
    learning_rate: float = 1e-3
    weight_decay: float = 1e-3  # ``reg_coef``: L2 added to the gradient, as torch Adam's weight_decay
    epochs: int = 2
    batch_size: int = 64
    obs_clip: float = 10.0
    time_scale: float = 1000.0
    # Standardise the observations by the demos' mean/std before the clip (not in the
    # reference). Read as they are, the relocate target vectors (spread 0.02-0.09 m over the mug
    # demos) enter the baseline at 0.002-0.009, so it is slow to learn the returns' dependence
    # on the target, and the advantages of carrying towards it stay noisy. Needs demos (dapg,
    # soil, gail). ``value/explained_variance`` in the training metrics shows the fit.
    normalize: bool = False


@dataclass(frozen=True)
class TRPOConfig:
    """The natural-gradient step shared by TRPO, DAPG, SOIL and GAIL+."""

    gamma: float = 0.995
    gae_lambda: float = 0.97
    max_kl: float = 0.01
    damping: float = 1e-4
    cg_iters: int = 10
    cg_tol: float = 1e-10  # residual tolerance (squared norm), as mjrl's cg_solve
    backtracks: int = 10  # halvings of the step
    accept_ratio: float = 0.1  # accept when gain > 0 and gain / expected gain > accept_ratio
    # Not in the reference (it does not check the KL in its line search): a step whose measured
    # KL exceeds kl_tolerance * max_kl is halved too. Set a large value to match the reference.
    kl_tolerance: float = 1.5
    # Take the step in demo-normalised coordinates: the policy read as acting on inputs and
    # outputs standardised by the demos' mean/std (mjrl's ``set_transformations``, which the
    # reference sets in BC pre-training and keeps in the network during RL). The exact natural
    # gradient does not change under this linear reparameterisation, but the damped 10-iteration
    # CG does, and it converges first along the directions of large curvature: in raw units the
    # relocate features palm-obj, palm-target and obj-target spread by 0.02-0.09 m over the mug
    # demos against 0.06-0.5 for the joint angles, so the weights reading them move least.
    # Needs demos (dapg, soil, gail); SOIL, which sees no demo actions, standardises the inputs
    # only. The state keeps the plain (folded) policy, so checkpoints keep DexMV's format.
    normalize: bool = False


@dataclass(frozen=True)
class BCConfig:
    """Behaviour cloning by MSE on the policy mean (mjrl ``BC``, loss_type MSE)."""

    epochs: int = 5  # used by DAPG's bc_init; the ``bc`` trainer runs one epoch per iteration
    batch_size: int = 32
    learning_rate: float = 1e-3
    # Fit on demo-normalised inputs and outputs (mean/std), as the reference's BC pre-training
    # does with mjrl's transformations; the result is folded into the plain MLP, so the policy
    # keeps the released DexMV format. Off by default: the committed results were trained
    # without it, and on the mug it did not make BC alone succeed (RESULTS.md).
    normalize: bool = False
    set_log_std: bool = True  # log_std = log(demo action std), as the reference
    # Added to that log_std. The demos' action spread is a poor exploration scale for a grasp:
    # the committed DAPG can policy keeps its grasp under its own log_std (the hand on the can
    # in 80 % of the steps) but loses it under log(demo action std) (6 %); with -1.0 added it
    # keeps it (82 %). BENCHMARKS.md has the measurement; 0 is the reference's value.
    log_std_offset: float = 0.0


@dataclass(frozen=True)
class DAPGConfig:
    """Demo samples with advantage lambda0 * lambda1^k added to the policy gradient."""

    lambda0: float = 0.1  # dapg-mug-example.yaml (mjrl default 1.0)
    lambda1: float = 0.99  # dapg-mug-example.yaml (mjrl default 0.95)
    # DAPG_ADV_W scales policy and demo advantages alike, so under the KL-normalised step it
    # changes nothing here; in the reference it only loosened the line-search ratio test.
    adv_w: float = 1e-2
    bc_init: bool = False  # BC pre-training with the ``bc`` section's settings


@dataclass(frozen=True)
class SOILConfig:
    """Inverse model f(s_t, s_t+1) -> a_t labels the demos, then the DAPG term."""

    lambda0: float = 0.01  # soil-clamp-example.yaml (default 0.1)
    lambda1: float = 0.99
    adv_w: float = 0.1  # SOIL.ADV_W (scale-free here, see DAPGConfig.adv_w)
    hidden: tuple[int, ...] = (64, 64)  # tanh
    last_layer_scale: float = 0.01
    steps: int = 500  # Adam steps per iteration
    batch_size: int = 32
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    # Ring buffer of (s_t, s_t+1, a_t) from all policy rollouts: 1e6 transitions as the
    # reference, which is 4 * (2 * obs + act) bytes each (432 MB for relocate) in the train state.
    buffer_size: int = 1_000_000


@dataclass(frozen=True)
class GAILConfig:
    """GAIL+ (DexMV's DensityONPG): a discriminator score added to the whitened advantage."""

    lambda0: float = 1.0  # weight lambda0 * lambda1^k on D(s, a); defaults keep it constant at 1
    lambda1: float = 1.0
    adv_w: float = 1.0  # DENSITY_ONPG_ADV_W (scale-free here, see DAPGConfig.adv_w)
    hidden: tuple[int, ...] = (64, 64)  # ReLU, sigmoid output
    steps: int = 100  # Adam steps per iteration
    batch_size: int = 32
    positive_fraction: float = 0.5  # 16 demo / 16 policy pairs, sampled with replacement
    learning_rate: float = 1e-3


@dataclass(frozen=True)
class BCTrainConfig:
    """``bc``: one epoch of behaviour cloning per iteration, evaluated every ``eval_every``."""

    algo: Literal["bc"] = "bc"
    num_iters: int = 5
    eval_every: int = 1
    eval_episodes: int = 20  # deterministic (mean action) episodes
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    bc: BCConfig = field(default_factory=BCConfig)


@dataclass(frozen=True)
class TRPOTrainConfig:
    """``trpo``: the paper's "RL" baseline; the base of the other on-policy trainers."""

    algo: Literal["trpo"] = "trpo"
    num_iters: int = 2000
    num_traj: int = 200  # trajectories of env.horizon steps per iteration
    # The reference runs 20 evaluation rollouts every iteration; raise eval_every to spend
    # fewer env steps on evaluation (num_iters must then be a multiple of it).
    eval_every: int = 1
    eval_episodes: int = 20
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    value: ValueConfig = field(default_factory=ValueConfig)
    trpo: TRPOConfig = field(default_factory=TRPOConfig)


@dataclass(frozen=True)
class DAPGTrainConfig(TRPOTrainConfig):
    algo: Literal["dapg"] = "dapg"
    dapg: DAPGConfig = field(default_factory=DAPGConfig)
    bc: BCConfig = field(default_factory=BCConfig)


@dataclass(frozen=True)
class SOILTrainConfig(TRPOTrainConfig):
    algo: Literal["soil"] = "soil"
    soil: SOILConfig = field(default_factory=SOILConfig)


@dataclass(frozen=True)
class GAILTrainConfig(TRPOTrainConfig):
    algo: Literal["gail"] = "gail"
    gail: GAILConfig = field(default_factory=GAILConfig)


TrainConfig = Union[BCTrainConfig, TRPOTrainConfig, DAPGTrainConfig, SOILTrainConfig, GAILTrainConfig]

_CLASSES = {
    "trpo": TRPOTrainConfig,
    "dapg": DAPGTrainConfig,
    "soil": SOILTrainConfig,
    "gail": GAILTrainConfig,
    "bc": BCTrainConfig,
}


def default_config(algo: str) -> TrainConfig:
    """The default config of ``algo`` (one of :data:`ALGOS`)."""
    if algo not in _CLASSES:
        raise ValueError(f"unknown algorithm {algo!r}; valid algorithms: {list(ALGOS)}")
    return _CLASSES[algo]()


def validate(cfg: TrainConfig) -> None:
    """Raises ValueError naming the field when a value is out of its valid range."""
    if not dataclasses.is_dataclass(cfg) or getattr(cfg, "algo", None) not in _CLASSES:
        raise ValueError(f"expected a config from algos.default_config(algo), got {type(cfg).__name__}")

    def positive(name: str, value) -> None:
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value!r}")

    positive("num_iters", cfg.num_iters)
    positive("eval_every", cfg.eval_every)
    positive("eval_episodes", cfg.eval_episodes)
    if cfg.num_iters % cfg.eval_every:
        raise ValueError(
            f"num_iters ({cfg.num_iters}) must be a multiple of eval_every ({cfg.eval_every})"
        )
    if any(h <= 0 for h in cfg.policy.hidden):
        raise ValueError(f"policy.hidden must hold positive sizes, got {cfg.policy.hidden}")
    if isinstance(cfg, TRPOTrainConfig):
        positive("num_traj", cfg.num_traj)
        positive("value.batch_size", cfg.value.batch_size)
        positive("value.epochs", cfg.value.epochs)
        positive("trpo.max_kl", cfg.trpo.max_kl)
        positive("trpo.cg_iters", cfg.trpo.cg_iters)
        positive("trpo.backtracks", cfg.trpo.backtracks)
        if not (0.0 < cfg.trpo.gamma <= 1.0 and 0.0 <= cfg.trpo.gae_lambda <= 1.0):
            raise ValueError(
                f"trpo.gamma must be in (0, 1] and trpo.gae_lambda in [0, 1], got "
                f"{cfg.trpo.gamma}, {cfg.trpo.gae_lambda}"
            )
        for name, on in (("trpo.normalize", cfg.trpo.normalize), ("value.normalize", cfg.value.normalize)):
            if on and cfg.algo == "trpo":
                raise ValueError(f"{name}=true standardises by the demos' statistics, and "
                                 "trpo uses no demos; use it with dapg, soil or gail")
    if isinstance(cfg, SOILTrainConfig):
        positive("soil.steps", cfg.soil.steps)
        positive("soil.batch_size", cfg.soil.batch_size)
        positive("soil.buffer_size", cfg.soil.buffer_size)
    if isinstance(cfg, GAILTrainConfig):
        positive("gail.steps", cfg.gail.steps)
        if not 0.0 < cfg.gail.positive_fraction < 1.0 or cfg.gail.batch_size < 2:
            raise ValueError(
                "gail.positive_fraction must be in (0, 1) and gail.batch_size >= 2, got "
                f"{cfg.gail.positive_fraction}, {cfg.gail.batch_size}"
            )
    if isinstance(cfg, (BCTrainConfig, DAPGTrainConfig)):
        positive("bc.batch_size", cfg.bc.batch_size)
        positive("bc.epochs", cfg.bc.epochs)
