"""Action estimation: MJX inverse dynamics against MuJoCo C, actuator inversion, replay."""

import copy

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from retarget import actions as act
from retarget.pipeline import estimate_actions
from retarget.robots import ADROIT, gymnasium_adroit_model

K = 64  # every inverse-dynamics call below pads to the same 512-state program: one compile


@pytest.fixture(scope="module")
def model():
    return gymnasium_adroit_model()


@pytest.fixture(scope="module")
def mx(model):
    return act.inverse_dynamics_model(model)


@pytest.fixture(scope="module")
def states(model):
    rng = np.random.default_rng(0)
    lo, hi = model.jnt_range[:30, 0], model.jnt_range[:30, 1]
    qpos = np.tile(model.qpos0, (K, 1))
    qpos[:, :30] = rng.uniform(lo, hi, (K, 30))
    qvel = np.zeros((K, model.nv))
    qvel[:, :30] = rng.normal(size=(K, 30))
    qacc = np.zeros((K, model.nv))
    qacc[:, :30] = 5.0 * rng.normal(size=(K, 30))
    return qpos, qvel, qacc


def _f32(*xs):
    return [jnp.asarray(x, jnp.float32) for x in xs]


def test_inverse_dynamics_matches_mujoco_c(model, mx, states):
    qpos, qvel, qacc = states
    rigid = np.asarray(act.joint_forces(mx, *_f32(qpos, qvel, qacc), "rigid_body"))
    dexmv = np.asarray(act.joint_forces(mx, *_f32(qpos, qvel, qacc), "dexmv"))
    d = mujoco.MjData(model)  # the full model: contacts, limits, tendons, friction loss
    for k in range(K):
        d.qpos[:], d.qvel[:], d.qacc[:] = qpos[k], qvel[k], qacc[k]
        mujoco.mj_inverse(model, d)
        ref = d.qfrc_inverse + d.qfrc_constraint  # the terms kept by "rigid_body"
        scale = np.abs(ref).max()
        np.testing.assert_allclose(rigid[k], ref, atol=2e-5 * scale)
        np.testing.assert_allclose(dexmv[k], ref - d.qfrc_bias, atol=2e-5 * scale)
    # gravity is in rigid_body and not in dexmv: the arm's vertical joint (ARTy) shows it
    assert np.mean(rigid[:, 1] - dexmv[:, 1]) > 40.0


def test_forward_dynamics_reproduces_qacc(model, mx, states):
    """ctrl from inverse dynamics, then MuJoCo C forward dynamics, gives back qacc."""
    qpos, qvel, qacc = states
    amap = act.actuator_map(model)
    qfrc = act.joint_forces(mx, *_f32(qpos, qvel, qacc), "rigid_body")
    ctrl = np.asarray(act.forces_to_ctrl(amap, qfrc, *_f32(qpos, qvel)))
    np.testing.assert_allclose(
        np.asarray(act.ctrl_to_force(amap, jnp.asarray(ctrl), *_f32(qpos, qvel))),
        np.asarray(qfrc)[:, np.asarray(amap.dof_index)], rtol=1e-4, atol=1e-4,
    )
    # the same terms the actions model: no constraints; no ctrl clamping (random states need more)
    free = copy.deepcopy(model)
    off = mujoco.mjtDisableBit
    free.opt.disableflags |= int(off.mjDSBL_CONTACT) | int(off.mjDSBL_CONSTRAINT) | int(off.mjDSBL_CLAMPCTRL)
    d = mujoco.MjData(free)
    for k in range(K):
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[k], qvel[k], ctrl[k]
        mujoco.mj_forward(free, d)
        np.testing.assert_allclose(d.qacc[:30], qacc[k, :30], atol=2e-4 * np.abs(qacc[k]).max() + 1e-3)


def _smooth_demo(model, frames=50):
    """A gentle 2 s motion of every joint around the middle of its range."""
    lo, hi = model.jnt_range[:30, 0], model.jnt_range[:30, 1]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    t = np.arange(frames) / 25.0
    phase = np.linspace(0, np.pi, 30)
    q = mid + 0.3 * half * np.sin(2 * np.pi * 0.5 * t[:, None] + phase)
    q[:, :6] = 0.3 * half[:6] * np.sin(2 * np.pi * 0.25 * t[:, None] + phase[:6])
    q[:, 1] += 0.1  # ARTy stays inside [0, 0.2]
    for f in ("FF", "MF", "RF", "LF"):  # distal joints follow the middle ones
        q[:, ADROIT.joints.index(f + "J0")] = q[:, ADROIT.joints.index(f + "J1")] * 0.00805 / 0.00705
    return q


def test_estimate_actions_in_range_and_replay_tracks(model):
    q = _smooth_demo(model)
    base = model.qpos0.copy()
    base[30] = 2.0  # move the relocate ball out of the way: this checks free-space tracking
    actions, qpos, qvel, qacc, info = estimate_actions(model, q[None], 25.0, base_qpos=base)
    M = 4 * (len(q) - 1) + 1
    assert actions.shape == (1, M, 30) and qpos.shape == (1, M, model.nq) and qacc.shape == (1, M, model.nv)
    a = np.asarray(actions[0])
    assert np.all(np.abs(a) <= 1.0)
    np.testing.assert_allclose(np.asarray(qpos[0, ::4, :30]), q, atol=1e-5)
    np.testing.assert_allclose(np.asarray(qpos[0, :, 30]), 2.0)
    raw = (np.asarray(info.ctrl) - model.actuator_ctrlrange.mean(1)) / (0.5 * np.ptp(model.actuator_ctrlrange, 1))
    assert int(info.clip_count) == int(np.sum(np.abs(raw) > 1.0))
    assert float(info.clip_fraction) < 0.05
    # open-loop replay in MuJoCo C with the env's control (5 x 0.002 s per action)
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = np.asarray(qpos[0, 0]), np.asarray(qvel[0, 0])
    mujoco.mj_forward(model, d)
    amap = act.actuator_map(model)
    ctrl = np.asarray(act.denormalize(amap, actions[0]))
    traj = [d.qpos[:30].copy()]
    for k in range(M - 1):
        d.ctrl[:] = ctrl[k]
        for _ in range(5):
            mujoco.mj_step(model, d)
        traj.append(d.qpos[:30].copy())
    err = np.asarray(traj) - np.asarray(qpos[0, :, :30])
    finger_rmse = np.sqrt(np.mean(err[:, 6:] ** 2))
    arm_pos = np.abs(err[:, :3]).max()
    assert finger_rmse < 0.05, finger_rmse
    assert arm_pos < 0.01, arm_pos


def test_estimate_actions_masks_and_validates(model):
    q = _smooth_demo(model, frames=30)
    mask = np.ones((1, 30))
    mask[0, 20:] = 0.0
    _, _, _, _, info = estimate_actions(model, q[None], 25.0, mask=mask)
    valid = np.asarray(info.mask[0])
    assert valid[: 4 * 19 + 1].all() and not valid[4 * 19 + 1 :].any()
    with pytest.raises(ValueError, match=r"\[B, T, 30\]"):
        estimate_actions(model, q, 25.0)


def test_padding_after_the_end_does_not_reach_the_valid_samples(model):
    """A batch pads shorter sequences; whatever the padding holds, the valid samples are those
    of the sequence held at its last frame (a step into the padding made the fit ring)."""
    q = np.asarray(_smooth_demo(model, frames=30))
    mask = np.ones((1, 30))  # the shapes of the test above: no new compilation
    mask[0, 20:] = 0.0
    held = np.concatenate([q[:20], np.repeat(q[19:20], 10, 0)])
    step = q.copy()
    step[20:, 6:] = np.asarray(model.jnt_range[6:30, 0])  # the hand jumps to its lower limits
    _, want, _, _, info = estimate_actions(model, held[None], 25.0, mask=mask)
    _, got, _, _, _ = estimate_actions(model, step[None], 25.0, mask=mask)
    valid = np.asarray(info.mask[0])
    np.testing.assert_allclose(np.asarray(got)[0, valid, :30], np.asarray(want)[0, valid, :30], atol=1e-6)


def test_actuator_map_rejects_what_it_cannot_invert():
    xml = """<mujoco><worldbody><body><joint name="j" type="hinge"/><geom size="0.1"/></body></worldbody>
    <actuator><motor joint="j"/></actuator></mujoco>"""
    with pytest.raises(ValueError, match="no ctrlrange"):
        act.actuator_map(mujoco.MjModel.from_xml_string(xml))
    xml2 = xml.replace('<motor joint="j"/>', '<general joint="j" dyntype="filter" ctrlrange="-1 1" ctrllimited="true"/>')
    with pytest.raises(ValueError, match="activation dynamics"):
        act.actuator_map(mujoco.MjModel.from_xml_string(xml2))


def test_env_model_is_supported():
    """The project's relocate env model (object free joint, contact sensors) works unchanged."""
    import envs

    from retarget.config import default_config
    from retarget.kinematics import forward_kinematics
    from retarget.problem import build_problem

    env_model = envs.make("relocate-mug").mj_model
    problem = build_problem(env_model, default_config(), use_wrist=True)
    assert len(problem.space.followers) == 4 and len(problem.space.free) == 26
    amap = act.actuator_map(env_model)
    assert amap.qpos_index == tuple(range(30)) and amap.dof_index == tuple(range(30))
    sensors = env_model.sensor_type.copy()
    act.inverse_dynamics_model(env_model)  # MJX loads it (sensors are neutralised in a copy)
    np.testing.assert_array_equal(env_model.sensor_type, sensors)  # the caller's model is untouched
    q = np.random.default_rng(0).uniform(env_model.jnt_range[:30, 0], env_model.jnt_range[:30, 1])
    fk = forward_kinematics(problem.tree, jnp.asarray(q, jnp.float32))
    d = mujoco.MjData(env_model)
    d.qpos[:30] = q
    mujoco.mj_kinematics(env_model, d)
    palm = mujoco.mj_name2id(env_model, mujoco.mjtObj.mjOBJ_BODY, "palm")
    np.testing.assert_allclose(np.asarray(fk.xpos[problem.palm_body]), d.xpos[palm], atol=2e-6)
