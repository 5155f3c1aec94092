"""Env contract, task logic and backends.

Native-backend tests are cheap (no physics compile); the MJX tests share one env and two
compiled functions (module fixtures) because each MJX compile takes 20-60 s on 2 cores.
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

import envs
from dexmv_jax.config import ConfigError
from envs import objects
from envs.physics import PhysicsState

# Identical solver settings on both backends whenever results are compared.
PARITY = ["physics.iterations=4", "physics.ls_iterations=6", "physics.cone=pyramidal",
          "physics.noslip_iterations=0"]


# Pitch the arm down (ARRx), forward (ARTz, +y) and sideways (ARTx, -x): the fingers reach the
# object on the table after about 13 control steps.
PUSH = jnp.zeros(30).at[3].set(0.5).at[2].set(0.6).at[0].set(0.6)


def random_actions(key, n, batch=None):
    shape = (n, 30) if batch is None else (n, batch, 30)
    return jax.random.uniform(key, shape, minval=-1.0, maxval=1.0)


# ----- registry and bad input --------------------------------------------------------------
def test_registry_lists_every_relocate_object():
    names = envs.registered()
    for obj in objects.RELOCATE_OBJECTS:
        assert f"relocate-{obj}" in names


def test_unknown_env_lists_valid_names():
    with pytest.raises(ValueError, match="relocate-mug"):
        envs.make("relocate-teapot")


def test_unknown_override_lists_valid_keys():
    with pytest.raises(ConfigError, match="object_scale"):
        envs.make("relocate-mug", object_scael=0.9)
    with pytest.raises(ConfigError, match="iterations"):
        envs.make("relocate-mug", overrides=["physics.iteratons=3"])


def test_unknown_object_and_backend_are_errors():
    with pytest.raises(ValueError, match="mustard_bottle"):
        envs.make("relocate-mug", obj="teapot")
    with pytest.raises(ValueError, match="native"):
        envs.make("relocate-mug", backend="warp")


# ----- every registered env on the native backend -------------------------------------------
@pytest.mark.parametrize("name", envs.registered())
def test_native_episode_shapes_and_finite(name):
    env = envs.make(name)
    batch = 4

    @jax.jit
    def episode(key):
        k0, k1 = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k0, batch))
        first_obs = state.obs

        def body(state, action):
            state = jax.vmap(env.step)(state, action)
            return state, (state.obs, state.reward, state.done)

        state, (obs, reward, done) = jax.lax.scan(body, state, random_actions(k1, env.horizon, batch))
        return first_obs, obs, reward, done, state

    first_obs, obs, reward, done, last = episode(jax.random.PRNGKey(0))
    assert env.observation_size == first_obs.shape[-1] == obs.shape[-1]
    assert env.observation_size == (39 if name.startswith("relocate-") else 43)  # DexMV's sizes
    assert env.action_size == 30 and env.horizon == env.cfg.horizon
    assert np.isfinite(np.asarray(obs)).all() and np.isfinite(np.asarray(reward)).all()
    done = np.asarray(done)
    assert done[-1].all() and not done[:-1].any()  # fixed-horizon episodes, as DexMV
    assert "success" in last.metrics and any(k.startswith("reward/") for k in last.metrics)


def test_reset_distribution_follows_dexmv():
    for obj, rs in (("mug", 0.25), ("mustard_bottle", 0.1)):
        env = envs.make(f"relocate-{obj}")
        state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 256))
        qpos = np.asarray(state.physics.qpos)
        target = np.asarray(state.physics.mocap_pos[:, 0])
        np.testing.assert_allclose(qpos[:, 30], 0.15 * rs - 0.1, atol=1e-6)  # DexMV's x is fixed
        assert np.abs(qpos[:, 31]).max() <= 0.15 * rs + 1e-6 and qpos[:, 31].std() > 0.01 * rs
        assert (target.min(0) >= np.array([-0.3, -0.15, 0.15]) - 1e-6).all()
        assert (target.max(0) <= np.array([0.1, 0.15, 0.25]) + 1e-6).all()
        np.testing.assert_allclose(qpos[:, :30], 0.0, atol=1e-7)  # the hand starts at qpos 0
        rest = np.broadcast_to(objects.object_info(obj).orientation, qpos[:, 33:37].shape)
        np.testing.assert_allclose(qpos[:, 33:37], rest, atol=1e-3)


def test_reset_to_reproduces_a_recorded_state():
    env = envs.make("relocate-tomato_soup_can")
    key = jax.random.PRNGKey(3)
    s0 = env.reset(key)
    s1 = jax.jit(env.step)(s0, jnp.full(30, 0.2))
    again = env.reset_to(key, s1.physics.qpos, s1.physics.qvel, s1.physics.mocap_pos)
    np.testing.assert_allclose(again.physics.qpos, s1.physics.qpos)
    np.testing.assert_allclose(again.obs[:30], s1.obs[:30], atol=1e-6)
    # After a step the positions in the obs are those MuJoCo computed before the last physics
    # step's integration (as DexMV's obs after mj_step); reset_to recomputes them: a 2 ms lag.
    np.testing.assert_allclose(again.obs[30:], s1.obs[30:], atol=5e-3)
    with pytest.raises(ValueError, match="nq"):
        env.reset_to(key, jnp.zeros(12))


def test_action_mapping_is_dexmv():
    env = envs.make("relocate-mug")
    lo, hi = env.mj_model.actuator_ctrlrange.T
    np.testing.assert_allclose(env.action_to_ctrl(jnp.ones(30)), hi, rtol=1e-6)
    np.testing.assert_allclose(env.action_to_ctrl(-jnp.ones(30)), lo, rtol=1e-6)
    np.testing.assert_allclose(env.action_to_ctrl(jnp.full(30, 5.0)), hi, rtol=1e-6)  # clipped
    np.testing.assert_allclose(env.action_to_ctrl(jnp.zeros(30)), (lo + hi) / 2, atol=1e-7)
    m = env.mj_model
    assert m.opt.timestep == 0.002 and env.cfg.physics.substeps == 5


# ----- task logic on constructed states ------------------------------------------------------
def _constructed(env, palm, obj, target, contact):
    base = env._init
    sd = np.array(base.sensordata)
    lay = env.sensors
    sd[slice(*lay.slices["palm"])] = palm
    sd[slice(*lay.slices["obj_pos"])] = obj
    sd[slice(*lay.slices["contact"])] = contact
    return base.replace(sensordata=jnp.asarray(sd, base.sensordata.dtype),
                        mocap_pos=jnp.asarray([target], base.mocap_pos.dtype))


def _dexmv_reward(palm, obj, target, contact, half_height):
    """DexMV's relocate reward, written out as in the reference."""
    palm, obj, target = map(np.asarray, (palm, obj, target))
    r = -0.1 * np.linalg.norm(palm - obj)
    if contact:
        r += 0.1
        lift = max(min(obj[2], target[2]) - half_height, 0)
        r += 50 * lift
        if lift > 0.015:
            r += 2.0 - 0.5 * np.linalg.norm(palm - target) - 1.5 * np.linalg.norm(obj - target)
            if np.linalg.norm(obj - target) < 0.1:
                r += 1 / (np.linalg.norm(obj - target) + 0.01)
    return r


@pytest.mark.parametrize("case", [
    # palm, obj, target, contact
    ((0.1, -0.2, 0.15), (-0.06, 0.0, 0.04), (0.0, 0.1, 0.2), 0),    # reaching
    ((-0.05, 0.0, 0.06), (-0.06, 0.0, 0.04), (0.0, 0.1, 0.2), 1),   # touching, not lifted
    ((-0.05, 0.0, 0.12), (-0.06, 0.0, 0.10), (0.0, 0.1, 0.2), 1),   # lifted, far from goal
    ((-0.01, 0.08, 0.20), (0.0, 0.07, 0.18), (0.0, 0.1, 0.2), 1),   # near the goal
    ((-0.01, 0.08, 0.20), (0.0, 0.07, 0.18), (0.0, 0.1, 0.2), 0),   # near the goal, let go
])
def test_reward_terms_match_hand_computation(case):
    env = envs.make("relocate-mug")
    palm, obj, target, contact = case
    phys = _constructed(env, palm, obj, target, contact)
    reward, metrics = env.evaluate(phys, {})
    expected = _dexmv_reward(palm, obj, target, contact, 0.5 * objects.object_info("mug").size[2])
    np.testing.assert_allclose(float(reward), expected, rtol=1e-5, atol=1e-6)
    terms = sum(float(v) for k, v in metrics.items() if k.startswith("reward/"))
    np.testing.assert_allclose(terms, expected, rtol=1e-5, atol=1e-6)
    obs = env.observe(phys, {})
    np.testing.assert_allclose(obs[30:33], np.subtract(palm, obj), atol=1e-6)
    np.testing.assert_allclose(obs[36:39], np.subtract(obj, target), atol=1e-6)


def test_success_flag_on_constructed_states():
    env = envs.make("relocate-sugar_box")
    target = (0.0, 0.0, 0.2)
    for dist, expect in ((0.05, 1.0), (0.099, 1.0), (0.101, 0.0), (0.3, 0.0)):
        phys = _constructed(env, (0, 0, 0.3), (dist, 0.0, 0.2), target, 0)
        _, metrics = env.evaluate(phys, {})
        assert float(metrics["success"]) == expect, dist


def test_object_mass_and_frame_in_the_scene():
    for obj in objects.RELOCATE_OBJECTS:
        env = envs.make(f"relocate-{obj}")
        m = env.mj_model
        body = m.body("object").id
        info = objects.object_info(obj)
        assert abs(m.body_mass[body] - info.mass_at_08) / info.mass_at_08 < 0.05


def test_native_batched_forward_is_per_state_mujoco():
    """The batched sensor pass (split over threads) gives each state MuJoCo C's own sensors,
    whatever its batch, its position in it, or the thread count."""
    import mujoco

    env = envs.make("relocate-tomato_soup_can")
    step = jax.jit(jax.vmap(env.step))
    s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), 600))
    for a in random_actions(jax.random.PRNGKey(2), 15, 600):  # varied states, some in contact
        s = step(s, a + PUSH)
    p = s.physics
    backend = env.unwrapped.backend
    m = backend.model
    args = [np.asarray(x) for x in (p.qpos, p.qvel, p.mocap_pos, p.mocap_quat, p.variant)]
    batched = backend._host_forward(np.float64, *args)
    d = mujoco.MjData(m)
    for i in (0, 299, 300, 599):
        d.qpos[:], d.qvel[:] = args[0][i], args[1][i]
        d.mocap_pos[:], d.mocap_quat[:] = args[2][i], args[3][i]
        mujoco.mj_forward(m, d)
        np.testing.assert_array_equal(batched[i], d.sensordata)
    flipped = backend._host_forward(np.float64, *(x[::-1] for x in args))
    np.testing.assert_array_equal(flipped[::-1], batched)
    one = type(backend)(m, backend.substeps, nthread=1)
    np.testing.assert_array_equal(one._host_forward(np.float64, *args), batched)
    empty = backend._host_forward(np.float64, *(x[:0] for x in args))
    assert empty.shape == (0, m.nsensordata)


def test_native_contact_sensor_sees_a_grasp_free_push():
    """Pushing the arm down onto the object must register hand-object contact."""
    env = envs.make("relocate-tomato_soup_can")
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    action = PUSH
    seen = 0.0
    for _ in range(60):
        s = step(s, action)
        seen = max(seen, float(s.metrics["contact"]))
    assert seen == 1.0


# ----- MJX backend ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mjx_env():
    return envs.make("relocate-mug", backend="mjx", overrides=PARITY)


@pytest.fixture(scope="module")
def native_parity_env():
    return envs.make("relocate-mug", backend="native", overrides=PARITY)


def _scan_fn(env):
    @jax.jit
    def run(qpos, mocap_pos, actions):
        state = env.reset_to(jax.random.PRNGKey(0), qpos, None, mocap_pos)

        def body(state, a):
            state = env.step(state, a)
            return state, (state.physics.qpos, state.obs, state.metrics["contact"])

        return jax.lax.scan(body, state, actions)[1]

    return run


@pytest.fixture(scope="module")
def mjx_scan(mjx_env):
    return _scan_fn(mjx_env)


@pytest.mark.timeout(600)
def test_mjx_batched_step_reruns_without_deadlock(mjx_env):
    """Regression test for the XLA CPU deadlock (jax 0.10.2): rerun a compiled batched step."""
    batch = 32
    step = jax.jit(jax.vmap(mjx_env.step))
    state = jax.jit(jax.vmap(mjx_env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    for i in range(6):
        state = step(state, jnp.zeros((batch, 30)))
        jax.block_until_ready(state.obs)
    assert np.isfinite(np.asarray(state.obs)).all()
    assert state.obs.shape == (batch, mjx_env.observation_size)


def _free_flight_inputs(env, key):
    """The object floats 0.5 m up (no contact), the arm moves, fingers stay open and apart.

    Fingers are held part-way open: at their joint limits (action -1) the limit constraints
    are active, and MJX and MuJoCo C resolve those differently by ~1e-4 rad.
    """
    qpos = env._init.qpos.at[32].set(0.5)
    actions = random_actions(key, 20) * 0.5
    actions = actions.at[:, 8:].set(-0.6)  # no self-contact, no finger at a limit
    actions = actions.at[:, 8].set(0.0).at[:, 12].set(0.0).at[:, 16].set(0.0).at[:, 21].set(0.0)
    return qpos, env._init.mocap_pos, actions


@pytest.mark.timeout(600)
def test_mjx_matches_native_without_contact(mjx_env, native_parity_env, mjx_scan):
    import mujoco

    qpos, mocap, actions = _free_flight_inputs(native_parity_env, jax.random.PRNGKey(1))
    q_native, obs_native, _ = _scan_fn(native_parity_env)(qpos, mocap, actions)
    q_mjx, obs_mjx, _ = mjx_scan(qpos, mocap, actions)
    assert np.isfinite(np.asarray(q_mjx)).all()
    # Precondition: the C simulation really was contact-free.
    m = native_parity_env.mj_model
    d = mujoco.MjData(m)
    for q in np.asarray(q_native):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        assert d.ncon == 0
    assert np.abs(np.asarray(q_native) - np.asarray(q_mjx)).max() <= 1e-4
    np.testing.assert_allclose(obs_native, obs_mjx, atol=1e-4)


@pytest.mark.timeout(600)
def test_mjx_matches_native_in_contact(mjx_env, native_parity_env, mjx_scan):
    env = native_parity_env
    # Drive the hand down onto the object with the native backend until they touch.
    s = env.reset(jax.random.PRNGKey(2))
    step = jax.jit(env.step)
    push = PUSH
    for _ in range(60):
        s = step(s, push)
        if float(s.metrics["contact"]) > 0:
            break
    assert float(s.metrics["contact"]) > 0
    # Then hold the joints where they are (position actuators: force = gain*ctrl + bias1*q, so
    # ctrl = -bias1/gain * q): fingers rest against the object while both engines integrate.
    m = env.mj_model
    hold_ctrl = -m.actuator_biasprm[:, 1] / m.actuator_gainprm[:, 0] * np.asarray(s.physics.qpos[:30])
    actions = jnp.tile(env.ctrl_to_action(jnp.asarray(hold_ctrl, jnp.float32)), (20, 1))
    run_native = _scan_fn(env)
    state_q = s.physics.qpos
    q_native, _, contact_native = run_native(state_q, s.physics.mocap_pos, actions)
    q_mjx, _, contact_mjx = mjx_scan(state_q, s.physics.mocap_pos, actions)
    # The fingers touch the object in the first steps (then the hand sags off it under gravity).
    assert np.asarray(contact_native)[:3].all() and np.asarray(contact_mjx)[:3].all()
    obj_native = np.asarray(q_native)[:, 30:33]
    obj_mjx = np.asarray(q_mjx)[:, 30:33]
    assert np.abs(obj_native - obj_mjx).max() <= 5e-3


def test_per_episode_scale_and_friction_inside_one_batch():
    """Each episode draws its object scale and friction; the physics follows per element."""
    env = envs.make("relocate-mug", scale_choices=(0.6, 0.8, 1.0), friction_choices=(0.8, 1.2))
    batch = 24
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    step = jax.jit(jax.vmap(env.step))
    for _ in range(30):  # the object drops onto the table and settles
        s = step(s, jnp.zeros((batch, 30)))
    scale = np.asarray(s.metrics["object_scale"])
    assert len(set(scale.tolist())) == 3 and len(set(np.asarray(s.metrics["friction_scale"]).tolist())) == 2
    # resting height = half the scaled mug height, per element
    half = 0.5 * objects.object_info("mug").size[2] * scale
    np.testing.assert_allclose(np.asarray(s.physics.qpos[:, 32]), half, atol=2e-3)
    with pytest.raises(ValueError, match="primitives"):
        envs.make("relocate-mug", collision="hull", scale_choices=(0.7, 0.8))
