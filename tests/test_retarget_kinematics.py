"""Forward kinematics, Jacobians and the tendon-coupled joint space against MuJoCo C."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from retarget import kinematics as K
from retarget.robots import ADROIT, Link, gymnasium_adroit_model


@pytest.fixture(scope="module")
def model():
    return gymnasium_adroit_model()


@pytest.fixture(scope="module")
def tree(model):
    links = list(ADROIT.tips) + list(ADROIT.middles) + list(ADROIT.palm_frame_links) + [Link("S_grasp", "site")]
    return K.build_tree(model, ADROIT.joints, links)


@pytest.fixture(scope="module")
def fk_and_jac():
    def f(tree, q):
        fk = K.forward_kinematics(tree, q)
        return fk, K.point_jacobians(tree, fk), K.rotation_jacobian(tree, fk, tree.body_index("palm"))

    return jax.jit(jax.vmap(f, in_axes=(None, 0)))


def _random_q(model, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = model.jnt_range[:30, 0], model.jnt_range[:30, 1]
    return rng.uniform(lo - 0.2, hi + 0.2, (n, 30))  # also outside the limits: FK does not care


def test_fk_matches_mujoco(model, tree, fk_and_jac):
    q = _random_q(model, 16, 0)
    fk, _, _ = fk_and_jac(tree, jnp.asarray(q, jnp.float32))
    d = mujoco.MjData(model)
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in tree.body_names]
    for k in range(len(q)):
        d.qpos[:30] = q[k]
        mujoco.mj_kinematics(model, d)
        np.testing.assert_allclose(fk.xpos[k], d.xpos[bodies], atol=2e-6)
        np.testing.assert_allclose(np.asarray(fk.xmat[k]).reshape(-1, 9), d.xmat[bodies], atol=2e-6)
        np.testing.assert_allclose(fk.xanchor[k], d.xanchor[:30], atol=2e-6)
        np.testing.assert_allclose(fk.xaxis[k], d.xaxis[:30], atol=2e-6)
        for i, key in enumerate(tree.point_names):
            kind, name = key.split(":")
            if kind == "site":
                ref = d.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)]
            else:
                ref = d.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)]
            np.testing.assert_allclose(fk.points[k, i], ref, atol=2e-6, err_msg=key)


def test_jacobians_match_mujoco(model, tree, fk_and_jac):
    q = _random_q(model, 8, 1)
    fk, jac, djac = fk_and_jac(tree, jnp.asarray(q, jnp.float32))
    d = mujoco.MjData(model)
    jp = np.zeros((3, model.nv))
    jr = np.zeros((3, model.nv))
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "palm")
    for k in range(len(q)):
        d.qpos[:30] = q[k]
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        for i, key in enumerate(tree.point_names):
            kind, name = key.split(":")
            if kind == "site":
                mujoco.mj_jacSite(model, d, jp, None, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name))
            else:
                mujoco.mj_jacBody(model, d, jp, None, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))
            np.testing.assert_allclose(jac[k, i], jp[:, :30], atol=5e-6, err_msg=key)
        # d R / d q_j = [w_j]x R, with w_j the rotational Jacobian column
        mujoco.mj_jacBody(model, d, None, jr, palm)
        R = d.xmat[palm].reshape(3, 3)
        for j in range(30):
            W = np.asarray(djac[k, :, :, j]) @ R.T
            np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], jr[:, j], atol=5e-6)
            np.testing.assert_allclose(W + W.T, 0.0, atol=5e-6)


def test_joint_space_reads_couplings_and_limits(model):
    space = K.joint_space(model, ADROIT.joints)
    names = ADROIT.joints
    followers = {names[f]: (names[l], r) for f, l, r in space.followers}
    assert set(followers) == {"FFJ0", "MFJ0", "RFJ0", "LFJ0"}
    for f, (l, ratio) in followers.items():
        assert l == f[:2] + "J1"
        assert ratio == pytest.approx(0.00805 / 0.00705)
    assert len(space.free) == 26
    # J1's range shrinks so that J0 = ratio * J1 stays inside [0, 1.571]
    col = space.free.index(names.index("FFJ1"))
    assert float(space.upper[col]) == pytest.approx(1.571 / (0.00805 / 0.00705), rel=1e-5)
    # coupled configurations round-trip through the free variables
    rng = np.random.default_rng(0)
    z = rng.uniform(np.asarray(space.lower), np.asarray(space.upper))
    q = np.asarray(space.to_q(jnp.asarray(z)))
    np.testing.assert_allclose(np.asarray(space.from_q(jnp.asarray(q))), z, atol=1e-5)
    # every coupling tendon of the model stays inside its range
    d = mujoco.MjData(model)
    d.qpos[:30] = q
    mujoco.mj_fwdPosition(model, d)
    for t in range(model.ntendon):
        lo, hi = model.tendon_range[t]
        assert lo - 1e-6 <= d.ten_length[t] <= hi + 1e-6, model.tendon(t).name
    # projection restores the coupling of an uncoupled vector
    q_bad = q.copy()
    q_bad[names.index("FFJ0")] += 0.3
    q_proj = np.asarray(space.project(jnp.asarray(q_bad)))
    assert q_proj[names.index("FFJ0")] == pytest.approx(
        q_proj[names.index("FFJ1")] * 0.00805 / 0.00705, abs=1e-5
    )


def test_bad_names_raise(model):
    with pytest.raises(ValueError, match="not in the model"):
        K.joint_ids(model, ["ARTx", "NOPE"])
    with pytest.raises(ValueError, match="not in the model"):
        K.build_tree(model, ADROIT.joints, [Link("S_nothere", "site")])
    with pytest.raises(ValueError, match="not in q_joints"):
        K.build_tree(model, ADROIT.joints[6:], [Link("S_fftip", "site")])


def test_hand_frame_is_a_rotation():
    pts = jnp.asarray(np.random.default_rng(0).normal(size=(10, 4, 3)))
    R = K.hand_frame(pts)
    np.testing.assert_allclose(np.asarray(jnp.einsum("nji,njk->nik", R, R)), np.tile(np.eye(3), (10, 1, 1)), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(np.asarray(R)), 1.0, atol=1e-5)
    # y runs from the wrist to the middle MCP
    y = np.asarray(pts[:, 2] - pts[:, 0])
    np.testing.assert_allclose(np.asarray(R[:, :, 1]), y / np.linalg.norm(y, axis=1, keepdims=True), atol=1e-5)


def test_arm_slides_follow_dexmv_joint2world(model, tree, fk_and_jac):
    """ARTx moves along -x, ARTy along +z, ARTz along +y of the world; the arm root is (0,-0.7,0.2)."""
    fk, jac, _ = fk_and_jac(tree, jnp.zeros((1, 30)))
    np.testing.assert_allclose(np.asarray(fk.xaxis[0, :3]), [[-1, 0, 0], [0, 0, 1], [0, 1, 0]], atol=2e-3)
    np.testing.assert_allclose(np.asarray(fk.xpos[0, tree.body_index("forearm")]), [0.0, -0.7, 0.2], atol=1e-6)
    # S_grasp at q = 0 sits where DexMV's port measured it
    grasp = tree.point_names.index("site:S_grasp")
    np.testing.assert_allclose(np.asarray(fk.points[0, grasp]), [-0.0069, -0.2, 0.1504], atol=2e-3)
