"""Butterworth low-pass filters in JAX (causal and zero-phase) and so(3) rotation filtering.

Coefficients are designed with ``scipy.signal.butter`` at trace time: ``fs``, ``cutoff`` and
``order`` are static Python numbers, the signal is traced. The recursions run as
``lax.scan`` over time, so the filters jit, vmap over demos and differentiate.

Zero-phase filtering reproduces ``scipy.signal.sosfiltfilt`` (odd extension of ``padlen``
samples at both ends, steady-state initial conditions); causal filtering reproduces
``scipy.signal.sosfilt`` started either at rest (``initial="zero"``, scipy's default) or in the
steady state of the first sample (``initial="steady"``, which avoids the start-up ramp from 0).

Variable-length sequences in a padded batch are handled with a per-sequence ``length``: the
samples at ``t >= length`` neither influence the result nor are changed (they are returned as
given), so filtering a padded batch equals filtering each valid prefix on its own.

DexMV itself filtered its keypoints causally with ``butter(2, 5, fs=100)`` although the data
are 25 Hz; :func:`dexmv_nominal` is that setting (an effective cutoff of 1.25 Hz on 25 Hz data).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from scipy import signal

from dexmv_jax import rotations


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """Low-pass settings.

    Attributes:
      cutoff_hz: -3 dB cutoff of one pass, Hz. Zero-phase filtering applies it twice, so
        its response at ``cutoff_hz`` is -6 dB.
      order: Butterworth order of one pass.
      zero_phase: forward-backward (no lag, offline) if True, else causal (lags, online).
      fs: sampling rate used for the design, Hz. ``None`` means the data's own frame rate,
        which is what the cutoff means physically; DexMV used a nominal 100.
      initial: causal start state: ``"steady"`` (as if the first sample had been held
        forever) or ``"zero"`` (at rest, like ``scipy.signal.sosfilt``'s default).
    """

    cutoff_hz: float = 5.0
    order: int = 2
    zero_phase: bool = True
    fs: float | None = None
    initial: Literal["steady", "zero"] = "steady"


def default_config() -> FilterConfig:
    """5 Hz, 2nd order, zero-phase, designed at the data's frame rate."""
    return FilterConfig()


def dexmv_nominal() -> FilterConfig:
    """DexMV's setting: 2nd order, 5 Hz at a nominal fs=100, causal (1.25 Hz on 25 Hz data).

    DexMV's ``sosfilt`` started from rest, which pulls the first ~10 frames toward 0; this
    preset starts in the steady state instead (``initial="zero"`` gives the exact scipy call).
    """
    return FilterConfig(cutoff_hz=5.0, order=2, zero_phase=False, fs=100.0, initial="steady")


PRESETS = {"default": default_config, "dexmv_nominal": dexmv_nominal}


def preset(name: str) -> FilterConfig:
    """A named filter preset; valid names are the keys of :data:`PRESETS`."""
    if name not in PRESETS:
        raise ValueError(f"unknown filter preset {name!r}; valid presets: {sorted(PRESETS)}")
    return PRESETS[name]()


@functools.lru_cache(maxsize=64)
def butter_sos(cutoff_hz: float, fs: float, order: int = 2) -> np.ndarray:
    """Second-order sections ``[n_sections, 6]`` of a digital Butterworth low-pass."""
    if not fs > 0:
        raise ValueError(f"sampling rate fs must be > 0 Hz, got {fs}")
    if not 0 < cutoff_hz < fs / 2:
        raise ValueError(
            f"cutoff {cutoff_hz} Hz must lie in (0, fs/2) = (0, {fs / 2}) Hz for fs={fs} Hz"
        )
    if order < 1:
        raise ValueError(f"filter order must be >= 1, got {order}")
    sos = signal.butter(order, cutoff_hz, btype="lowpass", fs=fs, output="sos")
    sos.setflags(write=False)
    return sos


def _default_padlen(sos: np.ndarray) -> int:
    # scipy.signal.sosfiltfilt's default.
    n = sos.shape[0]
    return 3 * (2 * n + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))


def _sosfilt_scan(sos: np.ndarray, x: jax.Array, zi: jax.Array) -> jax.Array:
    """Direct-form-II-transposed cascade along axis 0.

    Args:
      sos: ``[S, 6]`` sections (numpy constants).
      x: ``[T, C]`` signal.
      zi: ``[S, 2, C]`` initial section states.
    """
    b = jnp.asarray(sos[:, :3], x.dtype)
    a = jnp.asarray(sos[:, 4:], x.dtype)  # a0 == 1 for butter output

    def step(z, xt):
        u = xt
        new_z = []
        for s in range(sos.shape[0]):
            y = b[s, 0] * u + z[s, 0]
            z0 = b[s, 1] * u - a[s, 0] * y + z[s, 1]
            z1 = b[s, 2] * u - a[s, 1] * y
            new_z.append(jnp.stack([z0, z1]))
            u = y
        return jnp.stack(new_z), u

    _, y = jax.lax.scan(step, zi, x)
    return y


def _gather_time(x: jax.Array, idx: jax.Array) -> jax.Array:
    return jnp.take(x, idx, axis=0)


def lowpass(
    x: jax.Array,
    fs: float,
    cfg: FilterConfig | None = None,
    *,
    length: jax.Array | int | None = None,
    padlen: int | None = None,
) -> jax.Array:
    """Low-pass filters a sequence along its first axis.

    Args:
      x: ``[T, ...]`` signal, time first (use ``jax.vmap`` for a batch ``[B, T, ...]``).
      fs: the data's frame rate, Hz (static). Used for the design unless ``cfg.fs`` is set.
      cfg: filter settings; :func:`default_config` if None.
      length: number of valid leading samples (traced scalar allowed); samples at
        ``t >= length`` are returned unchanged and do not affect the rest. Default ``T``.
      padlen: zero-phase edge extension; scipy's default (9 for order 2) if None. It is
        reduced to ``length - 1`` for shorter sequences.

    Returns:
      ``[T, ...]`` filtered signal, same dtype.
    """
    cfg = default_config() if cfg is None else cfg
    x = jnp.asarray(x)
    if x.ndim < 1:
        raise ValueError(f"lowpass needs a [T, ...] sequence, got shape {x.shape}")
    T = x.shape[0]
    if T < 2:
        raise ValueError(f"lowpass needs at least 2 samples, got T={T}")
    design_fs = float(fs if cfg.fs is None else cfg.fs)
    sos = butter_sos(float(cfg.cutoff_hz), design_fs, int(cfg.order))
    zi_unit = signal.sosfilt_zi(sos)  # [S, 2] for a unit step
    feat_shape = x.shape[1:]
    flat = x.reshape(T, -1)
    C = flat.shape[1]
    dtype = flat.dtype if jnp.issubdtype(flat.dtype, jnp.floating) else jnp.float32
    flat = flat.astype(dtype)
    zi_unit = jnp.asarray(zi_unit, dtype)[:, :, None]  # [S, 2, 1]
    L = jnp.asarray(T if length is None else length, jnp.int32)
    L = jnp.clip(L, 1, T)
    t = jnp.arange(T)

    if not cfg.zero_phase:
        if cfg.initial not in ("steady", "zero"):
            raise ValueError(f"initial must be 'steady' or 'zero', got {cfg.initial!r}")
        if cfg.initial == "steady":
            z0 = zi_unit * flat[0][None, None, :]
        else:
            z0 = jnp.zeros((sos.shape[0], 2, C), dtype)
        y = _sosfilt_scan(sos, flat, z0)
        y = jnp.where((t < L)[:, None], y, flat)
        return y.reshape((T,) + feat_shape).astype(x.dtype)

    P = _default_padlen(sos) if padlen is None else int(padlen)
    if P < 0:
        raise ValueError(f"padlen must be >= 0, got {padlen}")
    p = jnp.minimum(P, L - 1)  # traced when length is traced
    N = T + 2 * P  # static buffer; the valid extended part is L + 2p long
    i = jnp.arange(N)
    last = L - 1
    # Odd extension of the valid prefix: [2x0 - x[p..1], x[0..L-1], 2x[L-1] - x[L-2..L-1-p]].
    k = i - p
    left = k < 0
    right = k > last
    src = jnp.where(left, -k, jnp.where(right, 2 * last - k, k))
    src = jnp.clip(src, 0, T - 1)
    vals = _gather_time(flat, src)
    ext = jnp.where(left[:, None], 2 * flat[0] - vals, vals)
    ext = jnp.where(right[:, None], 2 * flat[last] - vals, ext)
    n_ext = L + 2 * p
    # Beyond the valid extension hold the last value so the padding stays bounded.
    ext = jnp.where((i < n_ext)[:, None], ext, ext[jnp.clip(n_ext - 1, 0, N - 1)])

    fwd = _sosfilt_scan(sos, ext, zi_unit * ext[0][None, None, :])
    # Reverse the valid extended part only: rev[i] = fwd[n_ext - 1 - i].
    rev_idx = jnp.clip(jnp.where(i < n_ext, n_ext - 1 - i, i), 0, N - 1)
    rev = _gather_time(fwd, rev_idx)
    bwd = _sosfilt_scan(sos, rev, zi_unit * rev[0][None, None, :])
    out_ext = _gather_time(bwd, rev_idx)
    y = _gather_time(out_ext, jnp.clip(t + p, 0, N - 1))
    y = jnp.where((t < L)[:, None], y, flat)
    return y.reshape((T,) + feat_shape).astype(x.dtype)


def lowpass_rotations(
    R: jax.Array,
    fs: float,
    cfg: FilterConfig | None = None,
    *,
    length: jax.Array | int | None = None,
) -> jax.Array:
    """Low-pass filters a rotation sequence in so(3): log map, unwrap, filter, exp map.

    Unwrapping (:func:`dexmv_jax.rotations.unwrap_axis_angle`) removes the jumps of the
    axis-angle coordinates where the rotation passes through pi, so the filter sees a
    continuous signal.

    Args:
      R: ``[T, ..., 3, 3]`` rotation matrices, time first.
      fs: frame rate, Hz (static).
      cfg: filter settings.
      length: number of valid leading frames (see :func:`lowpass`).

    Returns:
      ``[T, ..., 3, 3]`` filtered rotations (exactly orthonormal up to float error).
    """
    R = jnp.asarray(R)
    if R.ndim < 3 or R.shape[-2:] != (3, 3):
        raise ValueError(f"lowpass_rotations needs [T, ..., 3, 3] rotations, got shape {R.shape}")
    w = rotations.unwrap_axis_angle(rotations.so3_log(R), axis=0)
    wf = lowpass(w, fs, cfg, length=length)
    out = rotations.so3_exp(wf)
    if length is not None:
        t = jnp.arange(R.shape[0]).reshape((-1,) + (1,) * (R.ndim - 1))
        out = jnp.where(t < length, out, R)
    return out


def lowpass_poses(
    T: jax.Array,
    fs: float,
    cfg: FilterConfig | None = None,
    *,
    length: jax.Array | int | None = None,
) -> jax.Array:
    """Filters poses ``[T, ..., 4, 4]``: positions with :func:`lowpass`, rotations in so(3)."""
    pos = lowpass(T[..., :3, 3], fs, cfg, length=length)
    rot = lowpass_rotations(T[..., :3, :3], fs, cfg, length=length)
    return rotations.se3(rot, pos)


def frequency_response(cfg: FilterConfig, fs: float, freqs_hz: np.ndarray) -> np.ndarray:
    """Magnitude response ``|H(f)|`` of the whole filter (squared for zero-phase), numpy."""
    design_fs = float(fs if cfg.fs is None else cfg.fs)
    sos = butter_sos(float(cfg.cutoff_hz), design_fs, int(cfg.order))
    # The data are sampled at fs, so evaluate the digital response at f/fs of the design rate.
    _, h = signal.sosfreqz(sos, worN=np.asarray(freqs_hz, float) * design_fs / fs, fs=design_fs)
    mag = np.abs(h)
    return mag**2 if cfg.zero_phase else mag
