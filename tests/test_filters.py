"""Butterworth filters (causal and zero-phase) and so(3) rotation filtering."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from dexmv_jax import filters as F
from dexmv_jax import rotations as R

RNG = np.random.default_rng(1)


def _amplitude(y, fs, f, skip):
    """Least-squares amplitude of a sinusoid of frequency f in y[skip:-skip]."""
    t = np.arange(len(y)) / fs
    sl = slice(skip, len(y) - skip)
    A = np.stack([np.sin(2 * np.pi * f * t[sl]), np.cos(2 * np.pi * f * t[sl])], 1)
    coef, *_ = np.linalg.lstsq(A, y[sl], rcond=None)
    return float(np.hypot(*coef))


def test_matches_scipy_sosfiltfilt_and_sosfilt():
    x = RNG.normal(size=(80, 4)).cumsum(0)
    sos = signal.butter(2, 5.0, fs=25.0, output="sos")
    zp = np.asarray(F.lowpass(jnp.asarray(x, jnp.float32), 25.0))
    np.testing.assert_allclose(zp, signal.sosfiltfilt(sos, x, axis=0), atol=1e-4)
    cz = np.asarray(F.lowpass(jnp.asarray(x, jnp.float32), 25.0, F.FilterConfig(zero_phase=False, initial="zero")))
    np.testing.assert_allclose(cz, signal.sosfilt(sos, x, axis=0), atol=1e-4)
    zi = signal.sosfilt_zi(sos)[:, :, None] * x[0]
    cs = np.asarray(F.lowpass(jnp.asarray(x, jnp.float32), 25.0, F.FilterConfig(zero_phase=False)))
    np.testing.assert_allclose(cs, signal.sosfilt(sos, x, axis=0, zi=zi)[0], atol=1e-4)


@pytest.mark.parametrize("fs", [25.0, 30.0])
@pytest.mark.parametrize("zero_phase", [True, False])
def test_passband_and_stopband_at_the_defaults(fs, zero_phase):
    cfg = F.FilterConfig(zero_phase=zero_phase)
    t = np.arange(int(8 * fs)) / fs
    low = np.sin(2 * np.pi * 1.0 * t)
    f_high = 0.8 * fs / 2
    high = np.sin(2 * np.pi * f_high * t)
    y = np.asarray(F.lowpass(jnp.asarray(np.stack([low, high], 1), jnp.float32), fs, cfg))
    skip = int(fs)
    a_low = _amplitude(y[:, 0], fs, 1.0, skip)
    a_high = _amplitude(y[:, 1], fs, f_high, skip)
    assert abs(a_low - 1.0) < 0.02, a_low
    assert 20 * np.log10(a_high) <= -20.0, a_high


def test_dexmv_nominal_preset_has_a_1_25_hz_cutoff_on_25_hz_data():
    cfg = F.dexmv_nominal()
    mag = F.frequency_response(cfg, 25.0, np.array([1.25, 5.0]))
    assert abs(mag[0] - 1 / np.sqrt(2)) < 1e-3  # causal: -3 dB at the effective cutoff
    assert mag[1] < 0.1  # the nominal 5 Hz is deep in the stop band on 25 Hz data
    assert F.preset("dexmv_nominal") == cfg
    with pytest.raises(ValueError, match="valid presets"):
        F.preset("dexmv")


def test_padded_batch_equals_each_sequence_alone():
    x = RNG.normal(size=(3, 40, 2)).cumsum(1)
    lengths = np.array([40, 25, 12])
    padded = x.copy()
    for b, L in enumerate(lengths):
        padded[b, L:] = 1e3  # garbage that must not leak in
    f = jax.jit(jax.vmap(lambda a, L: F.lowpass(a, 25.0, length=L)))
    y = np.asarray(f(jnp.asarray(padded, jnp.float32), jnp.asarray(lengths)))
    sos = signal.butter(2, 5.0, fs=25.0, output="sos")
    for b, L in enumerate(lengths):
        ref = signal.sosfiltfilt(sos, x[b, :L], axis=0, padlen=min(9, L - 1))
        np.testing.assert_allclose(y[b, :L], ref, atol=1e-3)
        np.testing.assert_array_equal(y[b, L:], padded[b, L:].astype(np.float32))


def test_rotation_filter_stays_continuous_through_pi():
    fs = 25.0
    t = np.arange(100) / fs
    axis = np.array([0.2, 0.9, -0.4]) / np.linalg.norm([0.2, 0.9, -0.4])
    angle = np.pi + 0.6 * np.sin(2 * np.pi * 0.5 * t)  # oscillates across pi
    truth = Rotation.from_rotvec(axis[None] * angle[:, None]).as_matrix()
    noise = Rotation.from_rotvec(0.03 * RNG.normal(size=(100, 3))).as_matrix()
    noisy = np.einsum("tij,tjk->tik", noise, truth)
    out = np.asarray(F.lowpass_rotations(jnp.asarray(noisy, jnp.float32), fs))
    assert np.asarray(R.orthonormality_error(jnp.asarray(out))).max() < 1e-5

    def angle_between(A, B):
        return np.asarray(R.rotation_angle(jnp.asarray(np.einsum("tji,tjk->tik", A, B), jnp.float32)))

    step = angle_between(out[:-1], out[1:])
    assert step.max() < 0.2  # the truth moves at most 0.6*2*pi*0.5/25 = 0.075 rad/frame
    err = angle_between(out, truth)
    assert err[5:-5].mean() < angle_between(noisy, truth)[5:-5].mean()
    # Without unwrapping, filtering the raw log map averages w and -w across pi: large errors.
    naive = np.asarray(R.so3_exp(F.lowpass(R.so3_log(jnp.asarray(noisy, jnp.float32)), fs)))
    assert angle_between(naive, truth).max() > 1.0 > err.max()


def test_bad_settings_raise():
    x = jnp.zeros((10, 2))
    with pytest.raises(ValueError, match="cutoff"):
        F.lowpass(x, 8.0)  # 5 Hz is above the Nyquist frequency of 8 Hz data
    with pytest.raises(ValueError, match="at least 2"):
        F.lowpass(jnp.zeros((1, 2)), 25.0)
    with pytest.raises(ValueError, match="initial"):
        F.lowpass(x, 25.0, F.FilterConfig(zero_phase=False, initial="rest"))
