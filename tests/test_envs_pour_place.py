"""Pour and place-inside envs: scene, reset, reward, score, contact semantics, both backends.

Native tests compile cheaply (the physics runs in MuJoCo C); each MJX test compiles one
program per env (reset + a short scan), which takes 60-110 s on 2 busy CPU cores.
"""

import math

import mujoco
import numpy as np
import pytest

import jax
import jax.numpy as jnp

import envs
from dexmv_jax.config import ConfigError
from envs import objects, pour

MUG_SIZE = np.array(objects.object_info("mug").size)
BANANA_SIZE = np.array(objects.object_info("banana").size)
H = math.sqrt(0.5)
MUG_UPRIGHT = (H, 0.0, 0.0, H)  # DexMV's rest orientation of the mug and the banana


@pytest.fixture(scope="module")
def pour_env():
    return envs.make("pour")


@pytest.fixture(scope="module")
def place_env():
    return envs.make("place_inside")


def quat_to_mat(q):
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def axis_quat(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2
    return np.array([math.cos(h), *(math.sin(h) * axis)])


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _constructed(env, palm, obj, quat, contact, qpos=None):
    """The env's initial state with the sensors (and optionally qpos) overwritten."""
    base = env._init
    sd = np.array(base.sensordata)
    lay = env.sensors
    sd[slice(*lay.slices["palm"])] = palm
    sd[slice(*lay.slices["obj_pos"])] = obj
    sd[slice(*lay.slices["obj_quat"])] = quat
    sd[slice(*lay.slices["contact"])] = contact
    q = base.qpos if qpos is None else jnp.asarray(qpos, base.qpos.dtype)
    return base.replace(sensordata=jnp.asarray(sd, base.sensordata.dtype), qpos=q)


# ----- registry and bad input --------------------------------------------------------------
def test_registered_with_config_errors_listing_valid_keys():
    assert {"pour", "place_inside"} <= set(envs.registered())
    with pytest.raises(ConfigError, match="num_particles"):
        envs.make("pour", num_particle=3)
    with pytest.raises(ConfigError, match="mug_scale"):
        envs.make("place_inside", overrides=["mug_scael=2.0"])
    with pytest.raises(ConfigError, match="iterations"):
        envs.make("pour", overrides=["physics.iteratons=3"])


@pytest.mark.parametrize("name, overrides, match", [
    ("pour", ["num_particles=0"], "num_particles"),
    ("pour", ["tank_size=(0.15,-0.15,0.12)"], "tank_size"),
    ("pour", ["success_threshold=1.5"], r"\[0, 1\]"),
    ("pour", ["offset_low=(0.1,0.0)"], "offset_low"),
    ("pour", ["collision=spheres"], "primitives"),
    ("place_inside", ["mug_bottom=cone"], "boxes"),
    ("place_inside", ["mug_bottom=cylinder", "physics.backend=mjx"], "native"),
    ("place_inside", ["score_points=0"], "score_points"),
    ("place_inside", ["hand_gap=-0.01"], "gap"),
])
def test_bad_values_raise_clear_errors(name, overrides, match):
    with pytest.raises(ValueError, match=match):
        envs.make(name, overrides=overrides)


# ----- every new env on the native backend --------------------------------------------------
@pytest.mark.parametrize("name", ["pour", "place_inside"])
def test_native_batched_episode_is_finite(name, request):
    env = request.getfixturevalue("pour_env" if name == "pour" else "place_env")
    batch = 4

    @jax.jit
    def episode(key):
        k0, k1 = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k0, batch))
        first = state.obs
        actions = jax.random.uniform(k1, (env.horizon, batch, 30), minval=-1.0, maxval=1.0)

        def body(state, action):
            state = jax.vmap(env.step)(state, action)
            return state, (state.obs, state.reward, state.done, state.metrics["score"])

        state, out = jax.lax.scan(body, state, actions)
        return first, out, state

    first, (obs, reward, done, score), last = episode(jax.random.PRNGKey(0))
    assert env.observation_size == 43 == first.shape[-1] == obs.shape[-1]
    assert obs.shape == (200, batch, 43) and env.horizon == 200 and env.action_size == 30
    assert np.isfinite(np.asarray(obs)).all() and np.isfinite(np.asarray(reward)).all()
    done = np.asarray(done)
    assert done[-1].all() and not done[:-1].any()
    score = np.asarray(score)
    assert ((score >= 0) & (score <= 1)).all()
    assert {"score", "success", "contact"} <= set(last.metrics)
    assert any(k.startswith("reward/") for k in last.metrics)
    if name == "pour":
        particles = np.asarray(env.particle_positions(last.physics))
        assert particles.shape == (batch, 12, 3) and np.isfinite(particles).all()
        on_table = np.all(np.abs(particles[..., :2]) < 0.6, axis=-1)
        assert (particles[..., 2][on_table] > 0.0).all()  # none fell through the table top
        assert particles[..., 2].min() > -1.0 - 0.01  # or through the floor, 1 m below it


# ----- pour: scene and reset ----------------------------------------------------------------
def test_pour_scene_follows_dexmv(pour_env):
    m = pour_env.mj_model
    assert abs(m.body_mass[m.body("mug").id] - 1.007) < 1e-9
    # 12 particles of radius 0.01 (4.19 g) on DexMV's 2x2x3 grid, 0.06 above the mug.
    assert pour_env.num_particles == 12 and m.nq == 30 + 7 + 36
    mug0 = np.array([0.14, -0.1, MUG_SIZE[2] / 2])
    grid = np.array([(x, y, z) for z in (-0.012, 0.0, 0.012) for x in (-0.006, 0.006)
                     for y in (-0.006, 0.006)])
    np.testing.assert_allclose(np.asarray(pour_env.particle_pos0), mug0 + [0, 0, 0.06] + grid,
                               atol=1e-6)
    p0 = m.geom("water_0_geom").id
    assert m.geom_size[p0, 0] == 0.01
    np.testing.assert_allclose(m.body_mass[m.body("water_0").id], 1000 * 4 / 3 * math.pi * 1e-6)
    assert m.dof_damping[m.joint("water_0_z").dofadr[0]] == 0.01
    np.testing.assert_allclose(m.geom_friction[p0], (1.0, 0.005, 0.0001))
    # The tank: 5 collision boxes, 4x the visual thickness, walls up to tank_z.
    tank = m.body("water_tank").id
    np.testing.assert_allclose(m.body_pos[tank], (-0.08, -0.1, 0.0))
    sizes = np.array([m.geom_size[m.geom(f"water_tank_{i}").id] for i in range(5)])
    np.testing.assert_allclose(sizes[0], (0.075, 0.075, 0.012))
    np.testing.assert_allclose(sizes[1], (0.012, 0.075, 0.06))
    np.testing.assert_allclose(m.geom_pos[m.geom("water_tank_1").id], (0.072, 0.0, 0.06))
    np.testing.assert_allclose(np.asarray(pour_env._init.mocap_pos[0]), (-0.03, -0.1, 0.24))
    # DexMV's pour hand.
    np.testing.assert_allclose(m.geom_size[m.geom("C_forearm1").id][:2], (0.08, 0.053))
    np.testing.assert_allclose(m.geom_size[m.geom("C_wrist").id][:2], (0.025, 0.02))
    assert m.geom("C_palm1").id >= 0
    wrj0 = m.joint("WRJ0").dofadr[0]
    assert (m.dof_damping[wrj0], m.dof_armature[wrj0]) == (0.05, 0.001)
    with pytest.raises(KeyError):
        m.geom("C_lfmetacarpal")


def test_particle_count_is_a_config_value():
    env = envs.make("pour", num_particles=5)
    assert env.mj_model.nq == 30 + 7 + 15
    offsets = pour.particle_offsets(5, 0.012)
    assert offsets.shape == (5, 3) and len({tuple(o) for o in offsets.round(6)}) == 5
    # the bottom layer stays where DexMV's full grid puts it
    np.testing.assert_allclose(offsets[:4, 2], -0.006)


def test_pour_reset_moves_mug_and_particles_together(pour_env):
    state = jax.jit(jax.vmap(pour_env.reset))(jax.random.split(jax.random.PRNGKey(1), 256))
    qpos = np.asarray(state.physics.qpos)
    offset = qpos[:, 30:32] - np.array([0.14, -0.1])
    assert offset[:, 0].min() >= -0.06 - 1e-6 and offset[:, 0].max() <= 0.04 + 1e-6
    assert offset[:, 1].min() >= -1e-6 and offset[:, 1].max() <= 0.1 + 1e-6
    assert offset.std(0).min() > 0.02  # really random
    slides = qpos[:, 37:].reshape(256, 12, 3)
    np.testing.assert_allclose(slides[..., :2], np.broadcast_to(offset[:, None], (256, 12, 2)),
                               atol=1e-6)
    np.testing.assert_allclose(slides[..., 2], 0.0, atol=1e-7)
    np.testing.assert_allclose(qpos[:, :30], 0.0, atol=1e-7)
    np.testing.assert_allclose(qpos[:, 33:37], np.broadcast_to(MUG_UPRIGHT, (256, 4)), atol=1e-3)


# ----- pour: reward and score on constructed states -----------------------------------------
def _pour_state(env, palm, mug, quat, contact, particles):
    qpos = np.array(env._init.qpos)
    qpos[env.particle_qpos:] = (np.asarray(particles) - np.asarray(env.particle_pos0)).ravel()
    return _constructed(env, palm, mug, quat, contact, qpos)


def _dexmv_pour_reward(palm, mug, quat, site, contact, particles, tank_pos=(-0.08, -0.1),
                       tank_size=(0.15, 0.15, 0.12)):
    """DexMV's ``WaterPouringEnv.reward`` written out in numpy."""
    palm, mug, site, p = map(np.asarray, (palm, mug, site, particles))
    n = len(p)
    rot = quat_to_mat(quat)
    local = (p - mug) @ rot  # R^T (p - mug) row by row
    half = MUG_SIZE / 2
    in_mug = ((np.abs(local[:, 0]) < half[0]) & (np.abs(local[:, 1]) < half[1])
              & (local[:, 2] > -half[2]) & (local[:, 2] < half[2] + 0.05))
    upper = np.asarray(tank_size[:2]) / 2 + tank_pos
    lower = -np.asarray(tank_size[:2]) / 2 + tank_pos
    above = ((p[:, 0] < upper[0] + 0.01) & (p[:, 0] > lower[0] - 0.01) & (p[:, 1] < upper[1] + 0.01)
             & (p[:, 1] > lower[1] - 0.01) & (p[:, 2] > 0))
    in_tank = ((p[:, 0] < upper[0]) & (p[:, 0] > lower[0]) & (p[:, 1] < upper[1])
               & (p[:, 1] > lower[1]) & (p[:, 2] < tank_size[2] / 2) & (p[:, 2] > 0))
    drop = np.sum(~in_mug & ~above) / n
    r = -0.1 * np.linalg.norm(palm - mug)
    if contact:
        r += 0.1
        lift = max(min(mug[2], site[2]) - MUG_SIZE[2] / 2, 0)
        r += 50 * lift
        if lift > 0.06:
            d = np.linalg.norm(mug - site)
            r += 2.0 - 0.5 * np.linalg.norm(palm - site) - 1.5 * d
            if d < 0.05:
                r += 1 / max(d, 0.03)
                r += np.arccos((rot @ np.array([0, 0, 1.0]))[2]) * 100
                r += np.sum(in_tank) * 100 / n
    r -= 0.1 * drop
    return r, np.mean(in_tank)


SITE = np.array([-0.03, -0.1, 0.24])


def _in_mug_particles(mug, quat, k):
    """k particles inside the mug (mug frame offsets rotated into the world)."""
    rot = quat_to_mat(quat)
    local = np.array([[-0.012 + 0.01 * (i % 2), 0.01 * (i // 2 % 2), 0.01 * (i // 4)] for i in range(k)])
    return mug + local @ rot.T


POUR_TILTED = quat_mul(axis_quat((1, 0, 0), 60.0), MUG_UPRIGHT)
POUR_CASES = {
    # palm, mug, mug quat, contact, (in tank, dropped on the table)
    "reaching": ((0.1, -0.3, 0.2), (0.14, -0.1, 0.0407), MUG_UPRIGHT, 0, (0, 0)),
    "touching": ((0.13, -0.15, 0.06), (0.14, -0.1, 0.07), MUG_UPRIGHT, 1, (0, 0)),
    "lifted_far": ((0.09, -0.15, 0.17), (0.1, -0.1, 0.15), MUG_UPRIGHT, 1, (0, 1)),
    "pouring": ((-0.02, -0.15, 0.25), SITE + (0.02, 0.0, -0.01), POUR_TILTED, 1, (4, 3)),
    "pouring_let_go": ((-0.02, -0.15, 0.25), SITE + (0.02, 0.0, -0.01), POUR_TILTED, 0, (4, 3)),
    "tilted_off_site": ((-0.02, -0.15, 0.25), SITE + (0.07, 0.0, 0.0), POUR_TILTED, 1, (7, 0)),
}


@pytest.mark.parametrize("case", list(POUR_CASES))
def test_pour_reward_terms_match_hand_computation(pour_env, case):
    palm, mug, quat, contact, (n_tank, n_drop) = POUR_CASES[case]
    mug = np.asarray(mug, float)
    tank = np.array([[-0.12 + 0.02 * i, -0.1 + 0.01 * (i % 3), 0.03] for i in range(n_tank)])
    dropped = np.array([[0.3, 0.3 + 0.03 * i, 0.01] for i in range(n_drop)]).reshape(-1, 3)
    inside = _in_mug_particles(mug, quat, 12 - n_tank - n_drop)
    particles = np.concatenate([tank.reshape(-1, 3), dropped, inside])
    phys = _pour_state(pour_env, palm, mug, quat, contact, particles)
    reward, metrics = pour_env.evaluate(phys, {})
    expected, frac = _dexmv_pour_reward(palm, mug, quat, SITE, contact, particles)
    np.testing.assert_allclose(float(reward), expected, rtol=1e-5, atol=1e-5)
    terms = sum(float(v) for k, v in metrics.items() if k.startswith("reward/"))
    np.testing.assert_allclose(terms, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(float(metrics["score"]), frac, atol=1e-6)
    np.testing.assert_allclose(float(metrics["drop_ratio"]), n_drop / 12, atol=1e-6)
    obs = np.asarray(pour_env.observe(phys, {}))
    np.testing.assert_allclose(obs[30:33], np.subtract(palm, mug), atol=1e-6)
    np.testing.assert_allclose(obs[33:36], np.subtract(palm, SITE), atol=1e-6)
    np.testing.assert_allclose(obs[36:39], mug - SITE, atol=1e-6)
    np.testing.assert_allclose(obs[39:43], quat, atol=1e-6)


def test_pour_score_counts_particles_strictly_inside_the_tank(pour_env):
    mug, quat = np.array([0.14, -0.1, 0.0407]), MUG_UPRIGHT
    inside = [(-0.08, -0.1, 0.03), (-0.01, -0.03, 0.059), (-0.154, -0.174, 0.001)]
    outside = [(-0.08, -0.1, 0.061),  # above half the tank height
               (-0.08 + 0.0751, -0.1, 0.03),  # just outside the footprint
               (-0.08, -0.1 - 0.0751, 0.03),
               (-0.08, -0.1, -0.001)]  # below the table top
    particles = np.array(inside + outside + [(0.3, 0.3, 0.01)] * 5)
    phys = _pour_state(pour_env, (0, -0.2, 0.2), mug, quat, 0, particles)
    _, metrics = pour_env.evaluate(phys, {})
    assert float(metrics["score"]) == pytest.approx(3 / 12)
    assert float(metrics["success"]) == 0.0
    # 6 of 12 in the tank is a success at DexMV's default threshold 0.5, 5 is not
    for k, expect in ((6, 1.0), (5, 0.0), (12, 1.0)):
        parts = np.array([(-0.08, -0.1, 0.03)] * k + [(0.3, 0.3, 0.01)] * (12 - k))
        _, metrics = pour_env.evaluate(_pour_state(pour_env, (0, -0.2, 0.2), mug, quat, 0, parts), {})
        assert float(metrics["success"]) == expect, k
        assert float(metrics["score"]) == pytest.approx(k / 12)


def test_pour_success_threshold_is_configurable():
    env = envs.make("pour", success_threshold=0.25)
    parts = np.array([(-0.08, -0.1, 0.03)] * 3 + [(0.3, 0.3, 0.01)] * 9)
    _, metrics = env.evaluate(_pour_state(env, (0, -0.2, 0.2), (0.14, -0.1, 0.04), MUG_UPRIGHT,
                                          0, parts), {})
    assert float(metrics["success"]) == 1.0


# ----- place inside: scene and reset --------------------------------------------------------
def test_place_scene_follows_dexmv(place_env):
    m = place_env.mj_model
    banana = m.body("banana").id
    assert abs(m.body_mass[banana] - 0.226) < 1e-6
    np.testing.assert_allclose(m.body_pos[banana], (0.0, 0.1, BANANA_SIZE[2] / 2 * 0.8), atol=1e-9)
    np.testing.assert_allclose(m.body_pos[m.body("mug").id], (0.0, 0.0, MUG_SIZE[2] / 2 * 1.5))
    hand = [i for i in range(m.ngeom) if m.geom(i).name.startswith("C_")]
    assert len(hand) == 18  # no C_palm1 and no C_lfmetacarpal
    for i in hand:
        assert m.geom_priority[i] == 10
        np.testing.assert_allclose(m.geom_solref[i], (0.02, 20.0))
        np.testing.assert_allclose(m.geom_solimp[i], (0.9, 0.95, 0.001, 0.1, 2.0))
        assert (m.geom_margin[i], m.geom_gap[i]) == (0.0, 0.03)
    np.testing.assert_allclose(m.geom_size[m.geom("C_forearm1").id][:2], (0.05, 0.06))
    mug_geoms = [i for i in range(m.ngeom) if m.geom_bodyid[i] == m.body("mug").id
                 and m.geom_contype[i]]
    assert all((m.geom_margin[i], m.geom_gap[i]) == (0.0, 0.03) for i in mug_geoms)
    wrj0 = m.joint("WRJ0").dofadr[0]
    assert (m.dof_damping[wrj0], m.dof_armature[wrj0]) == (0.05, 0.001)
    assert m.actuator_gainprm[m.actuator("A_ARRx").id, 0] == 500.0
    weak = envs.make("place_inside", large_force=False).mj_model
    assert weak.actuator_gainprm[weak.actuator("A_ARRx").id, 0] == 250.0
    assert weak.actuator_gainprm[weak.actuator("A_ARTx").id, 0] == 500.0  # DexMV: rotations only


def test_place_reset_follows_dexmv(place_env):
    state = jax.jit(jax.vmap(place_env.reset))(jax.random.split(jax.random.PRNGKey(2), 256))
    qpos = np.asarray(state.physics.qpos)
    assert qpos[:, 30].min() >= -0.15 - 1e-6 and qpos[:, 30].max() <= 0.15 + 1e-6
    assert qpos[:, 31].min() >= 0.1 - 1e-6 and qpos[:, 31].max() <= 0.2 + 1e-6
    assert qpos[:, 30].std() > 0.05 and qpos[:, 31].std() > 0.02
    np.testing.assert_allclose(qpos[:, 32], BANANA_SIZE[2] / 2 * 0.8, atol=1e-7)
    np.testing.assert_allclose(qpos[:, 33:37], np.broadcast_to(MUG_UPRIGHT, (256, 4)), atol=1e-6)
    np.testing.assert_allclose(qpos[:, :30], 0.0, atol=1e-7)


# ----- place inside: reward and score on constructed states ---------------------------------
def _dexmv_place_reward(palm, obj, quat, contact, qpos, mug_scale=1.5, obj_scale=0.8):
    """DexMV's ``MugPlaceObjectEnv.reward`` written out in numpy."""
    palm, obj = np.asarray(palm, float), np.asarray(obj, float)
    rot = quat_to_mat(quat)
    mug_top = np.array([0, 0, MUG_SIZE[2] / 2 * mug_scale]) + [0, 0, MUG_SIZE[2] / 2 * mug_scale]
    max_lift = mug_top[2] + BANANA_SIZE[1] * obj_scale / 3
    r = -0.1 * np.linalg.norm(palm - obj)
    dxy = np.linalg.norm(obj[:2] - mug_top[:2])
    vert = np.arccos(rot[2, 1])
    lift = max(min(obj[2], max_lift) - BANANA_SIZE[2] / 2, 0)
    if contact:
        r += 0.2 + lift * 2
        if lift > mug_top[2]:
            r += 0.2 - 0.5 * np.linalg.norm(palm[:2] - mug_top[:2]) - dxy
            if dxy < 0.05:
                r += 0.5 + (np.pi / 2 - vert) * 0.5
            if dxy < 0.03:
                r += 0.3
    if dxy < 0.03 and vert < np.deg2rad(45):
        r += (max_lift - lift) * 12
        if lift < (mug_top[2] + max_lift) / 2:
            r += 0.5 + (np.pi / 2 - np.abs(np.asarray(qpos)[6:30]).mean()) * 2
        if not contact or lift <= mug_top[2]:
            r += 1 - dxy + 0.5 + (np.pi / 2 - vert) * 0.5
        if not contact:
            r += 1.2 + 2 * lift
    return r


BANANA_UP = axis_quat((1, 0, 0), 90.0)  # its long (y) axis vertical
PLACE_CASES = {
    # palm, banana, quat, contact
    "reaching": ((0.0, -0.2, 0.15), (0.0, 0.15, 0.0146), MUG_UPRIGHT, 0),
    "grasped_low": ((0.0, 0.12, 0.08), (0.0, 0.15, 0.05), MUG_UPRIGHT, 1),
    "carried_far": ((0.1, 0.05, 0.2), (0.1, 0.1, 0.16), MUG_UPRIGHT, 1),
    "carried_over_mug": ((0.01, -0.04, 0.2), (0.02, 0.0, 0.16), BANANA_UP, 1),
    "near_mug_tilted": ((0.01, -0.04, 0.2), (0.04, 0.0, 0.18), axis_quat((1, 0, 0), 60.0), 1),
    "lowering": ((0.01, -0.04, 0.13), (0.01, 0.01, 0.12), axis_quat((1, 0, 0), 120.0), 1),
    "released_inside": ((0.0, -0.1, 0.2), (0.01, 0.0, 0.09), BANANA_UP, 0),
}


@pytest.mark.parametrize("case", list(PLACE_CASES))
def test_place_reward_terms_match_hand_computation(place_env, case):
    palm, banana, quat, contact = PLACE_CASES[case]
    qpos = np.array(place_env._init.qpos)
    qpos[6:30] = np.linspace(-0.2, 1.2, 24)  # some finger closure for the open-hand term
    phys = _constructed(place_env, palm, banana, quat, contact, qpos)
    reward, metrics = place_env.evaluate(phys, {})
    expected = _dexmv_place_reward(palm, banana, quat, contact, qpos)
    np.testing.assert_allclose(float(reward), expected, rtol=1e-5, atol=1e-5)
    terms = sum(float(v) for k, v in metrics.items() if k.startswith("reward/"))
    np.testing.assert_allclose(terms, expected, rtol=1e-5, atol=1e-5)
    obs = np.asarray(place_env.observe(phys, {}))
    mug = np.array([0.0, 0.0, MUG_SIZE[2] / 2 * 1.5])
    np.testing.assert_allclose(obs[30:33], np.subtract(palm, banana), atol=1e-6)
    np.testing.assert_allclose(obs[33:36], palm - mug, atol=1e-6)
    np.testing.assert_allclose(obs[36:39], banana - mug, atol=1e-6)
    np.testing.assert_allclose(obs[39:43], quat, atol=1e-6)


def _fresh_inside_fraction(pos, quat, mug_scale=1.5, n=20000):
    """An independent estimate (other samples, numpy) of the banana volume inside the cylinder."""
    pts = objects.sample_interior_points("banana", n, scale=0.8, seed=7)
    world = pos + pts @ quat_to_mat(quat).T
    rel = world - [0, 0, MUG_SIZE[2] / 2 * mug_scale]
    inside = (np.hypot(rel[:, 0], rel[:, 1]) < 0.045 * mug_scale) & (np.abs(rel[:, 2]) < 0.04 * mug_scale)
    return inside.mean()


@pytest.mark.parametrize("pose, expect_success", [
    (((0.0, 0.0, 0.061), BANANA_UP), 1.0),  # upright in the mug: most of it inside
    (((0.0, 0.0, 0.121), BANANA_UP), 0.0),  # half out of the top
    (((0.0, 0.15, 0.0146), MUG_UPRIGHT), 0.0),  # on the table beside the mug
    (((0.02, 0.01, 0.07), axis_quat((1, 0, 0), 70.0)), 1.0),  # leaning in the mug
])
def test_place_inside_score_on_constructed_poses(place_env, pose, expect_success):
    pos, quat = np.asarray(pose[0]), np.asarray(pose[1])
    phys = _constructed(place_env, (0, -0.2, 0.2), pos, quat, 0)
    _, metrics = place_env.evaluate(phys, {})
    score = float(metrics["score"])
    assert abs(score - _fresh_inside_fraction(pos, quat)) < 0.04  # 1024 samples: SE <= 0.016
    assert float(metrics["success"]) == expect_success
    assert float(metrics["success"]) == float(score >= 0.5)


def test_place_inside_score_is_exact_at_the_extremes():
    env = envs.make("place_inside", mug_scale=3.0, score_points=256)
    # A mug of scale 3 (r 0.135, half height 0.12) holds the whole banana in any orientation.
    for quat in (MUG_UPRIGHT, BANANA_UP, axis_quat((1, 1, 0), 37.0)):
        score = float(env.inside_score(jnp.asarray([0.0, 0.0, MUG_SIZE[2] / 2 * 3.0]), jnp.asarray(quat)))
        assert score == 1.0
    assert float(env.inside_score(jnp.asarray([0.5, 0.5, 0.02]), jnp.asarray(MUG_UPRIGHT))) == 0.0


# ----- contact margin and gap: MuJoCo 4 semantics and the place task's translation ----------
def test_mujoco4_sums_margins_and_detects_within_margin_plus_gap():
    """The facts the place task's margin/gap translation rests on (MuJoCo 4.0.1)."""

    def contacts(ma, ga, mb, gb, z):
        xml = f"""<mujoco><worldbody>
          <geom type="box" size=".05 .05 .05" margin="{ma}" gap="{ga}"/>
          <body pos="0 0 {z}"><freejoint/><geom type="sphere" size=".01" margin="{mb}" gap="{gb}"/></body>
        </worldbody></mujoco>"""
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        return [(c.dist, c.includemargin, c.exclude) for c in d.contact[:d.ncon]]

    # distance 0.035: margins 0.02 + 0.02 add up to 0.04 (MuJoCo 2.0 took the max, 0.02)
    (dist, include, exclude), = contacts(0.02, 0, 0.02, 0, 0.095)
    assert include == pytest.approx(0.04) and exclude == 0
    # DexMV's margin = gap = 0.03: active 3 cm before touch under MuJoCo 4
    (dist, include, exclude), = contacts(0.03, 0.03, 0, 0, 0.075)
    assert dist == pytest.approx(0.015) and include == pytest.approx(0.03) and exclude == 0
    # margin 0, gap 0.03: detected (exclude 1: in the gap, no force) up to 3 cm, then nothing
    (dist, include, exclude), = contacts(0.0, 0.03, 0, 0, 0.075)
    assert include == 0.0 and exclude == 1
    assert contacts(0.0, 0.03, 0, 0, 0.095) == []


def _hover_banana_under_palm(env):
    """The first mj_forward state, moving the banana down past the palm, where it is near
    (detected contacts) but not touching (every distance > 3 mm)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    hand = np.isin(m.geom_bodyid, np.asarray(
        [b for b in range(m.nbody) if m.body(b).name and _in_hand(m, b)]))
    banana_geoms = m.geom_bodyid == m.body("banana").id
    palm = None
    for drop in np.linspace(-0.05, 0.15, 401):
        d.qpos[:] = m.qpos0
        mujoco.mj_forward(m, d)
        if palm is None:
            palm = d.site_xpos[m.site("S_grasp").id].copy()
        d.qpos[env.banana_qpos:env.banana_qpos + 3] = palm - (0.0, 0.0, drop)
        mujoco.mj_forward(m, d)
        ours = [c for c in d.contact[:d.ncon]
                if (hand[c.geom1] and banana_geoms[c.geom2]) or (hand[c.geom2] and banana_geoms[c.geom1])]
        if ours and min(c.dist for c in ours) > 0.003:
            return d, ours
    raise AssertionError("no hovering configuration found")


def _in_hand(m, b):
    root = m.body("forearm").id
    while b > 0 and b != root:
        b = m.body_parentid[b]
    return b == root


def test_place_contact_counts_within_3cm_without_pushing(place_env):
    """DexMV's reward counts hand geoms within 3 cm as contact; only touch exerts force."""
    d, contacts = _hover_banana_under_palm(place_env)
    assert all(c.exclude == 1 and c.efc_address == -1 for c in contacts)
    assert d.sensordata[slice(*place_env.sensors.slices["contact"])][0] > 0
    # The literal XML values under MuJoCo 4 make the same contacts active (pushing).
    literal = envs.make("place_inside", hand_margin=0.03, mug_margin=0.03)
    m = literal.mj_model
    d2 = mujoco.MjData(m)
    d2.qpos[:] = d.qpos
    mujoco.mj_forward(m, d2)
    active = [c for c in d2.contact[:d2.ncon] if c.exclude == 0
              and m.geom_bodyid[c.geom2] == m.body("banana").id]
    assert active and all(c.efc_address >= 0 for c in active)


# ----- MJX backend: one compile per env, 12 steps -------------------------------------------
def _mjx_rollout(env, steps=12):
    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k0, 2))
        first = state.obs
        actions = 0.5 * jax.random.uniform(k1, (steps, 2, 30), minval=-1.0, maxval=1.0)

        def body(state, action):
            state = jax.vmap(env.step)(state, action)
            return state, (state.obs, state.reward, state.metrics["score"])

        state, out = jax.lax.scan(body, state, actions)
        return first, out, state

    return run(jax.random.PRNGKey(0))


@pytest.mark.timeout(600)
def test_mjx_pour_steps_and_matches_native_at_reset(pour_env):
    env = envs.make("pour", backend="mjx")
    first, (obs, reward, score), last = _mjx_rollout(env)
    assert obs.shape == (12, 2, 43) and np.isfinite(np.asarray(obs)).all()
    assert np.isfinite(np.asarray(reward)).all()
    assert ((np.asarray(score) >= 0) & (np.asarray(score) <= 1)).all()
    particles = np.asarray(env.particle_positions(last.physics))
    mug = np.asarray(env.sensors.get(last.physics.sensordata, "obj_pos"))
    assert particles[..., 2].min() > 0.03  # they rest in the mug, not on or through the table
    assert np.linalg.norm(particles[..., :2] - mug[:, None, :2], axis=-1).max() < 0.05
    # Same reset (sensors and mocap site) as the native backend.
    native = jax.vmap(pour_env.reset)(jax.random.split(jax.random.split(jax.random.PRNGKey(0))[0], 2))
    np.testing.assert_allclose(np.asarray(first), np.asarray(native.obs), atol=1e-5)


@pytest.mark.timeout(600)
def test_mjx_place_inside_steps_and_matches_native_at_reset(place_env):
    env = envs.make("place_inside", backend="mjx")
    first, (obs, reward, score), last = _mjx_rollout(env)
    assert obs.shape == (12, 2, 43) and np.isfinite(np.asarray(obs)).all()
    assert np.isfinite(np.asarray(reward)).all()
    assert (np.asarray(score) == 0).all()  # the banana is still on the table
    banana = np.asarray(env.sensors.get(last.physics.sensordata, "obj_pos"))
    assert banana[:, 2].min() > 0.005 and banana[:, 2].max() < 0.03
    native = jax.vmap(place_env.reset)(jax.random.split(jax.random.split(jax.random.PRNGKey(0))[0], 2))
    np.testing.assert_allclose(np.asarray(first), np.asarray(native.obs), atol=1e-5)


# ----- fidelity: DexMV's released policies (needs ../shared) --------------------------------
@pytest.mark.shared
@pytest.mark.parametrize("task, floor", [("pour", 0.35), ("place_inside", 0.1)])
def test_released_policy_moves_the_task_score(shared_dir, task, floor):
    """DexMV's released policies transfer to our envs (mean final score of 16 episodes).

    Measured (native, these 16 episodes, noslip 0 / 20): pour 0.57 / 0.58, place inside
    0.26 / 0.23 (100-episode means 0.52-0.52 and 0.22-0.24). The floors lie well below those
    and well above what the known transfer failures give on the same episodes: pour 0.23 /
    0.24 and place inside 0.00 / 0.05 with the gymnasium model's wrist (WRJ0) damping, place
    inside 0.0 with DexMV's margin = gap = 0.03 read literally under MuJoCo 4.
    Deterministic (fixed key, mean actions, MuJoCo C).
    """
    from dexmv_jax import pretrained
    from dexmv_jax.evaluation import make_evaluate

    env = envs.make(task)
    params = pretrained.load_dexmv_policy(
        shared_dir / "reference" / "dexmv_pretrained" / f"{task}.npz")
    evaluate = make_evaluate(env, lambda obs: pretrained.mean_action(params, obs), 16)
    out = evaluate(jax.random.PRNGKey(0))
    assert float(np.mean(out["score"])) > floor
