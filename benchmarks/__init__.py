"""Benchmarks: each script prints a table (BENCHMARKS.md records them with their commands)."""

import numpy as np

OBJ_ADR = 30  # qpos address of the relocate object's free joint (after the 30 robot joints)


def print_rows(first: str, rows: dict, fmt: str = ".2f") -> None:
    """Prints ``rows`` (name -> {column: number}, the same columns in each) as a markdown table
    whose first column, headed ``first``, holds the names."""
    cols = list(next(iter(rows.values())))
    print(f"| {first} | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for name, row in rows.items():
        print(f"| {name} | " + " | ".join(format(row[c], fmt) for c in cols) + " |")


def require_relocate(env_name: str, what: str) -> None:
    """Raises unless ``env_name`` is a relocate env: the grip and target-following benchmarks read
    the object's pose from the relocate scene's qpos layout (its free joint after the 30 robot joints)."""
    if not env_name.startswith("relocate"):
        raise ValueError(f"{what} is for {env_name}; this benchmark needs a relocate env (the object's "
                         f"free joint after the 30 robot joints)")


def load_dataset(path: str, keys: tuple[str, ...]) -> dict:
    """``keys`` of a robot-demo ``.npz`` of ``experiments.translate``; a file without some of
    them is refused, naming the ones it lacks."""
    with np.load(path, allow_pickle=False) as f:
        missing = [k for k in keys if k not in f.files]
        if missing:
            raise ValueError(f"{path} has no {missing}: pass a robot-demo dataset of experiments.translate "
                             f"(one holds {list(keys)})")
        return {k: f[k] for k in keys}
