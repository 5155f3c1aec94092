"""Benchmarks: each script prints a table (BENCHMARKS.md records them with their commands)."""


def print_rows(first: str, rows: dict, fmt: str = ".2f") -> None:
    """Prints ``rows`` (name -> {column: number}, the same columns in each) as a markdown table
    whose first column, headed ``first``, holds the names."""
    cols = list(next(iter(rows.values())))
    print(f"| {first} | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for name, row in rows.items():
        print(f"| {name} | " + " | ".join(format(row[c], fmt) for c in cols) + " |")
