"""Command-line entry points (thin: parse a config, call the library, write results)."""

import os

# Headless rendering for the mp4s the experiments write; must be set before mujoco loads.
os.environ.setdefault("MUJOCO_GL", "egl")
