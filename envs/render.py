"""Headless rendering of physics states and mp4 writing.

MuJoCo's offscreen renderer needs an OpenGL context: ``MUJOCO_GL=egl`` on GPU machines,
``MUJOCO_GL=osmesa`` on CPU-only machines (Debian: ``libosmesa6``). It must be set before
``mujoco`` is imported; :func:`ensure_gl_backend` picks one when the user has not.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np


def ensure_gl_backend() -> str:
    """Sets ``MUJOCO_GL`` to a headless backend if unset; returns the one in use."""
    return os.environ.setdefault("MUJOCO_GL", "egl")


def render_states(model, physics: Any, *, width: int = 320, height: int = 240,
                  camera: str | int | None = None) -> np.ndarray:
    """Renders ``[T]`` physics states (a PhysicsState with leading time axis) to ``[T, H, W, 3]``."""
    import mujoco

    qpos = np.asarray(physics.qpos).reshape(-1, model.nq)
    mocap_pos = np.asarray(physics.mocap_pos).reshape(qpos.shape[0], model.nmocap, 3)
    mocap_quat = np.asarray(physics.mocap_quat).reshape(qpos.shape[0], model.nmocap, 4)
    data = mujoco.MjData(model)
    frames = np.zeros((qpos.shape[0], height, width, 3), np.uint8)
    cam = -1 if camera is None else camera
    if camera is None and model.ncam:
        cam = 0
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        for t in range(qpos.shape[0]):
            data.qpos[:] = qpos[t]
            data.mocap_pos[:] = mocap_pos[t]
            data.mocap_quat[:] = mocap_quat[t]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            frames[t] = renderer.render()
    return frames


def write_video(frames: np.ndarray, path: str, fps: float = 25.0) -> str:
    """Writes ``[T, H, W, 3]`` uint8 frames to an mp4 (H.264 via imageio-ffmpeg)."""
    import imageio.v2 as imageio

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
        for f in frames:
            w.append_data(np.asarray(f, np.uint8))
    return path


def rollout_video(env: Any, states: Any, path: str, *, every: int = 4, width: int = 320,
                  height: int = 240, camera: str | int | None = None) -> str:
    """Writes an mp4 of a rollout: ``states`` is a State with a leading time axis ``[T, ...]``."""
    physics = states.physics
    import jax

    sub = jax.tree.map(lambda x: np.asarray(x)[::every], physics)
    frames = env.unwrapped.render(sub, width=width, height=height, camera=camera)
    control_hz = 1.0 / (env.unwrapped.mj_model.opt.timestep * env.unwrapped.cfg.physics.substeps)
    return write_video(frames, path, fps=control_hz / every)
