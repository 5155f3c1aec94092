"""Environment registry: ``envs.make(name, **overrides)`` and ``envs.registered()``.

Names: ``relocate-<object>`` for the five DexMV relocate objects, ``pour`` and
``place_inside``. Overrides are config
fields, either as keywords (``envs.make("relocate-mug", horizon=200, backend="mjx")``;
``backend`` is short for ``physics.backend``) or as ``key.sub=value`` strings
(``envs.make("relocate-mug", overrides=["physics.iterations=4"])``).
"""

from __future__ import annotations

from typing import Any, Callable, Iterable

from dexmv_jax.config import ConfigError, apply_overrides

_REGISTRY: dict[str, tuple[Callable[[], Any], Callable[[Any], Any]]] = {}

RELOCATE_OBJECTS = ("mustard_bottle", "sugar_box", "tomato_soup_can", "large_clamp", "mug")


def register(name: str, default_config: Callable[[], Any], factory: Callable[[Any], Any]) -> None:
    _REGISTRY[name] = (default_config, factory)


def registered() -> list[str]:
    """Every registered env name."""
    return sorted(_REGISTRY)


def default_config(name: str) -> Any:
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; registered envs: {registered()}")
    return _REGISTRY[name][0]()


def make_config(name: str, overrides: Iterable[str] = (), **kwargs: Any) -> Any:
    """The resolved config of env ``name`` after keyword and ``key=value`` overrides."""
    cfg = default_config(name)
    if "backend" in kwargs:
        kwargs["physics.backend"] = kwargs.pop("backend")
    try:
        cfg = apply_overrides(cfg, kwargs)
        cfg = apply_overrides(cfg, list(overrides))
    except ConfigError as e:
        raise ConfigError(f"env {name!r}: {e}") from None
    return cfg


def make(name: str, overrides: Iterable[str] = (), **kwargs: Any) -> Any:
    """Builds env ``name`` (see the module docstring for overrides)."""
    cfg = make_config(name, overrides, **kwargs)
    return _REGISTRY[name][1](cfg)


def make_from_config(name: str, cfg: Any) -> Any:
    """Builds env ``name`` from an already resolved config."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; registered envs: {registered()}")
    return _REGISTRY[name][1](cfg)


def _lazy(module: str, attr: str, *args: Any) -> Callable[..., Any]:
    """``envs.<module>.<attr>(*args, ...)``, imported on first use: `import envs` stays light."""

    def call(*more: Any) -> Any:
        import importlib

        return getattr(importlib.import_module(f"envs.{module}"), attr)(*args, *more)

    return call


def _register_builtin() -> None:
    for obj in RELOCATE_OBJECTS:
        register(f"relocate-{obj}", _lazy("relocate", "default_config", obj), _lazy("relocate", "Relocate"))
    register("pour", _lazy("pour", "default_config"), _lazy("pour", "Pour"))
    register("place_inside", _lazy("place_inside", "default_config"), _lazy("place_inside", "PlaceInside"))


_register_builtin()
