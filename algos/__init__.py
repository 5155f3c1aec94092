"""Functional DexMV trainers: TRPO ("RL"), DAPG, SOIL, GAIL+ and BC, each one XLA program.

::

    import algos
    cfg = algos.default_config("dapg")
    train = algos.make_train(cfg, env, demos, callback=algos.print_progress)
    state, metrics = jax.jit(train)(jax.random.key(0))
"""

from algos.config import ALGOS, default_config, validate
from algos.train import TrainFns, TrainState, check_resumable, make_train, make_train_fns, print_progress, train_resumable

__all__ = [
    "ALGOS",
    "TrainFns",
    "TrainState",
    "check_resumable",
    "default_config",
    "make_train",
    "make_train_fns",
    "print_progress",
    "train_resumable",
    "validate",
]
