"""Tests of the YCB objects (envs.objects): frames, collision fit, masses, MJX layout, scaling."""

from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from envs import objects, scene

SCALE = 0.8
# DexMV's masses at scale 0.8 (reference section 1.4)
DEXMV_MASS = {"mug": 0.417, "mustard_bottle": 0.683, "sugar_box": 0.706, "tomato_soup_can": 0.370,
              "large_clamp": 0.242, "banana": 0.226}
DEXMV_SIZE = {
    "mustard_bottle": (0.0576, 0.0959, 0.1913), "sugar_box": (0.0495, 0.0940, 0.1760),
    "tomato_soup_can": (0.0677, 0.0679, 0.1018), "large_clamp": (0.1659, 0.1216, 0.0364),
    "mug": (0.1169, 0.0930, 0.0813), "banana": (0.1088, 0.1784, 0.0366),
    "potted_meat_can": (0.0576, 0.1015, 0.0835), "foam_brick": (0.05263, 0.077842, 0.051131),
}
DEXMV_ORIENTATION = {"mustard_bottle": (0.5, 0, 0, 0.866), "mug": (0.707, 0, 0, 0.707),
                     "large_clamp": (0, 0, 0, 1)}


def _plane_scene(name, *, scale=SCALE, collision="primitives", pos=None, **kw):
    spec = mujoco.MjSpec()
    floor = spec.worldbody.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = np.array([1.0, 1.0, 0.1])
    geoms = objects.add_object(spec, name, scale=scale, collision=collision, pos=pos, **kw)
    objects.add_target_marker(spec, name, scale=scale)
    return spec.compile(), geoms


def _adroit_scene(name, *, collision="primitives", zero_margins=False, scale=SCALE, **kw):
    spec = scene.load_adroit_spec()
    scene.apply_dexmv_hand_edits(spec, variant="relocate")
    if zero_margins:  # MJX: no margin on any geom that may touch a mesh
        for g in spec.geoms:
            g.margin = 0.0
    geoms = objects.add_object(spec, name, scale=scale, collision=collision, **kw)
    objects.add_target_marker(spec, name, scale=scale)
    return spec.compile(), geoms


@pytest.fixture(scope="module")
def plane_models():
    return {n: _plane_scene(n) for n in objects.ALL_OBJECTS}


def _body_frame_points(model, data, geom_id, body_id):
    """Vertices of a mesh geom in its body's frame."""
    mesh = model.geom_dataid[geom_id]
    start, num = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    v = model.mesh_vert[start:start + num]
    world = v @ data.geom_xmat[geom_id].reshape(3, 3).T + data.geom_xpos[geom_id]
    return (world - data.xpos[body_id]) @ data.xmat[body_id].reshape(3, 3)


def _geom_extreme_points(model, data, geom_id, body_id):
    """Points whose bounding box is the geom's (box corners; capsule end caps), body frame."""
    rot = data.geom_xmat[geom_id].reshape(3, 3)
    size = model.geom_size[geom_id]
    if model.geom_type[geom_id] == mujoco.mjtGeom.mjGEOM_CAPSULE:
        ends = np.array([[0, 0, -size[1]], [0, 0, size[1]]]) @ rot.T + data.geom_xpos[geom_id]
        world = (ends[:, None, :] + size[0] * np.concatenate([np.eye(3), -np.eye(3)])[None]).reshape(-1, 3)
    else:
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        world = (signs * size) @ rot.T + data.geom_xpos[geom_id]
    return (world - data.xpos[body_id]) @ data.xmat[body_id].reshape(3, 3)


# ----- names and errors -------------------------------------------------------------------

def test_unknown_names_and_modes_raise_with_the_valid_ones():
    with pytest.raises(ValueError) as e:
        objects.object_info("spoon")
    for name in objects.ALL_OBJECTS:
        assert name in str(e.value)
    spec = mujoco.MjSpec()
    with pytest.raises(ValueError, match="mustard_bottle"):
        objects.add_object(spec, "spam")
    with pytest.raises(ValueError, match="primitives"):
        objects.add_object(spec, "mug", collision="voxels")
    with pytest.raises(ValueError, match="positive"):
        objects.add_object(spec, "mug", scale=-1.0)
    objects.add_object(spec, "mug")
    with pytest.raises(ValueError, match="already has a body"):
        objects.add_object(spec, "mug")
    child = spec.worldbody.add_body()
    child.name = "holder"
    with pytest.raises(ValueError, match="world body"):
        objects.add_object(spec, "mug", parent=child, body_name="held")
    assert objects.RELOCATE_OBJECTS == ("mustard_bottle", "sugar_box", "tomato_soup_can",
                                        "large_clamp", "mug")


def test_object_info_matches_dexmv_tables():
    for name, size in DEXMV_SIZE.items():
        info = objects.object_info(name)
        assert info.size == pytest.approx(size)
        assert info.name == name and info.ycb_name.endswith(name)
    assert objects.object_info("mug").video_id == 14
    assert objects.object_info("mustard_bottle").video_id == 5
    for name, quat in DEXMV_ORIENTATION.items():
        assert objects.object_info(name).orientation == pytest.approx(quat)


# ----- frames, fit, mass ------------------------------------------------------------------

@pytest.mark.parametrize("name", objects.ALL_OBJECTS)
def test_frame_collision_fit_mass_and_rest_pose(plane_models, name):
    model, geoms = plane_models[name]
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body(geoms.body_name).id
    info = objects.object_info(name)

    # aligned visual mesh: extents equal DexMV's YCB_SIZE x scale within 2 mm per axis
    verts = _body_frame_points(model, data, model.geom(geoms.visual_geom).id, body)
    extent = np.ptp(verts, axis=0)
    np.testing.assert_allclose(extent, np.array(DEXMV_SIZE[name]) * SCALE, atol=0.002)
    # the bounding-box centre is the body origin (DexMV's object position)
    np.testing.assert_allclose((verts.min(0) + verts.max(0)) / 2, 0.0, atol=1e-4)

    # the collision primitives' bounding box lies within 5 mm of the mesh's, per side
    corners = np.concatenate([_geom_extreme_points(model, data, model.geom(g).id, body)
                              for g in geoms.collision_geoms])
    np.testing.assert_allclose(corners.min(0), verts.min(0), atol=0.005)
    np.testing.assert_allclose(corners.max(0), verts.max(0), atol=0.005)
    # and their surface follows the mesh surface (median distance a few mm)
    import trimesh

    v, f = objects.aligned_mesh(name)
    surface = trimesh.Trimesh(v * SCALE, f, process=False).sample(5000, seed=0)
    dist = np.abs(objects.primitive_sdf(surface, objects.collision_primitives(name, scale=SCALE)))
    assert np.median(dist) < 0.004 and np.percentile(dist, 90) < 0.008

    # mass: DexMV's within 5 % (the others from the documented rule), explicit inertia
    mass = model.body_mass[body]
    if name in DEXMV_MASS:
        assert mass == pytest.approx(DEXMV_MASS[name], rel=0.05)
    else:
        assert 0.1 < mass < 0.6
    inertia = model.body_inertia[body]
    assert np.all(inertia > 0) and inertia.max() <= inertia.sum() - inertia.max() + 1e-12

    # rest orientation = DexMV's YCB_ORIENTATION, resting on z = 0 at the default pos
    q = np.asarray(info.orientation) / np.linalg.norm(info.orientation)
    np.testing.assert_allclose(model.body_quat[body], q, atol=1e-6)
    assert model.body_pos[body][2] == pytest.approx(info.size[2] * SCALE / 2)

    # free joint with DexMV's parameters; collision geoms group 3, visual group 1 only
    joint = model.joint(geoms.joint)
    assert joint.type == mujoco.mjtJoint.mjJNT_FREE
    dofs = model.jnt_dofadr[joint.id] + np.arange(6)
    np.testing.assert_allclose(model.dof_damping[dofs], 0.0)
    np.testing.assert_allclose(model.dof_frictionloss[dofs], 0.001)
    np.testing.assert_allclose(model.dof_armature[dofs], 0.001)
    for g in geoms.collision_geoms:
        gid = model.geom(g).id
        assert model.geom_group[gid] == 3 and model.geom_margin[gid] == 0.0
        assert model.geom_condim[gid] == 4
        np.testing.assert_allclose(model.geom_solref[gid], (-6000.0, -300.0))
    vis = model.geom(geoms.visual_geom).id
    assert model.geom_contype[vis] == 0 and model.geom_conaffinity[vis] == 0
    assert model.geom_group[vis] == 1


def test_mug_handle_points_along_plus_x_and_pour_mass():
    v, _ = objects.aligned_mesh("mug")
    # the handle side reaches further from the body axis (x = -0.012) than the other side
    assert v[:, 0].max() - (-0.012) > (-0.012) - v[:, 0].min() + 0.01
    spec = mujoco.MjSpec()
    objects.add_object(spec, "mug", scale=1.0, mass_at_08=objects.POUR_MUG_MASS_AT_08)
    model = spec.compile()
    assert model.body_mass[model.body("object").id] == pytest.approx(1.007, rel=1e-6)


@pytest.mark.parametrize("name", objects.ALL_OBJECTS)
def test_dropped_object_settles_upright(name):
    info = objects.object_info(name)
    model, geoms = _plane_scene(name, pos=(0.0, 0.0, info.size[2] * SCALE / 2 + 0.02))
    data = mujoco.MjData(model)
    body = model.body(geoms.body_name).id
    for _ in range(750):  # 1.5 s
        mujoco.mj_step(model, data)
    assert data.xpos[body][2] == pytest.approx(info.size[2] * SCALE / 2, abs=0.003)
    assert np.abs(data.qvel[:6]).max() < 1e-2
    q_rest = np.asarray(info.orientation) / np.linalg.norm(info.orientation)
    angle = 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(data.xquat[body], q_rest))))))
    assert angle < 3.0  # the sugar box scan is skewed by ~2 deg


# ----- the shared primitive layout and MJX -----------------------------------------------

def test_relocate_objects_share_one_geom_layout(plane_models):
    layouts = {}
    for name in objects.ALL_OBJECTS:
        model, geoms = plane_models[name]
        ids = [model.geom(g).id for g in geoms.collision_geoms]
        layouts[name] = tuple(int(t) for t in model.geom_type[ids])
    ref = layouts["mug"]
    assert len(ref) == objects.PRIMITIVE_BOX_BUDGET
    assert set(ref) == {int(mujoco.mjtGeom.mjGEOM_BOX)}
    for name in objects.RELOCATE_OBJECTS + ("potted_meat_can", "foam_brick"):
        assert layouts[name] == ref, name
    # parked slots are tiny and strictly inside the object's other primitives
    for name in objects.ALL_OBJECTS:
        prims = objects.collision_primitives(name, scale=SCALE)
        for p in prims:
            if p.parked:
                assert max(p.size) < 1e-3
                assert objects.primitive_sdf(np.array([p.pos]), prims)[0] < -0.005


def test_mjx_put_model_accepts_every_object_with_identical_collision_groups():
    from mujoco import mjx
    from mujoco.mjx._src import collision_driver

    groups = {}
    for name in objects.ALL_OBJECTS:
        model, _ = _adroit_scene(name)
        mjx.put_model(model)
        groups[name] = sorted(
            (tuple(int(t) for t in k.types), tuple(int(i) for i in k.data_ids), int(k.condim), len(v))
            for k, v in collision_driver._geom_groups(model).items())
    for name in objects.RELOCATE_OBJECTS:
        assert groups[name] == groups["mug"], name
    # hull mode: MJX wants margin 0 on every geom that can touch the meshes
    model, geoms = _adroit_scene("large_clamp", collision="hull")
    with pytest.raises(NotImplementedError, match="margin"):
        mjx.put_model(model)
    model, geoms = _adroit_scene("large_clamp", collision="hull", zero_margins=True)
    mjx.put_model(model)
    nverts = [model.mesh_vertnum[model.geom_dataid[model.geom(g).id]] for g in geoms.collision_geoms]
    assert len(nverts) == 5 and max(nverts) <= objects.HULL_MAX_VERTICES


@pytest.mark.parametrize("name", ["mug", "tomato_soup_can", "banana"])
def test_hull_mode_covers_the_mesh(name):
    v, _ = objects.aligned_mesh(name)
    parts = objects.hull_parts(name)
    assert all(len(p) <= objects.HULL_MAX_VERTICES for p in parts)
    hull_pts = np.concatenate(parts)
    np.testing.assert_allclose(hull_pts.min(0), v.min(0), atol=0.002)
    np.testing.assert_allclose(hull_pts.max(0), v.max(0), atol=0.002)


# ----- per-episode scale, friction, object ---------------------------------------------------

def _object_rows(model, geoms):
    gids = np.array([model.geom(g).id for g in geoms.collision_geoms])
    body = model.body(geoms.body_name).id
    dofs = model.jnt_dofadr[model.joint(geoms.joint).id] + np.arange(6)
    return gids, body, dofs


@pytest.mark.parametrize("target,scale", [("mug", 1.0), ("sugar_box", 0.9), ("large_clamp", 0.7)])
def test_param_fields_match_a_rebuilt_model(target, scale):
    pos = (0.0, 0.0, 0.1)
    base, geoms = _adroit_scene("mug", pos=pos)
    rebuilt, _ = _adroit_scene(target, scale=scale, pos=pos, friction=(0.7, 0.3, 0.02))
    fields = objects.object_param_fields(base, geoms, scale, (0.7, 0.3, 0.02),
                                         name=None if target == "mug" else target)
    gids, body, dofs = _object_rows(base, geoms)
    nodes = base.body_bvhadr[body] + np.arange(base.body_bvhnum[body])
    rows = {"geom": gids, "body": np.array([body]), "dof": dofs, "bvh": nodes}
    np.testing.assert_array_equal(fields["geom_sameframe"][gids], 0)  # generic transform
    for key, value in fields.items():
        if key == "geom_sameframe":
            continue
        r = rows[key.split("_")[0]]
        if key == "body_subtreemass":
            r = np.array([body, 0])
        np.testing.assert_allclose(value[r], getattr(rebuilt, key)[r], rtol=1e-6, atol=1e-9,
                                   err_msg=key)
        other = np.setdiff1d(np.arange(len(value)), r)
        np.testing.assert_array_equal(value[other], getattr(base, key)[other], err_msg=key)
    # every other model field that differs belongs to the visual mesh, the initial pose,
    # tracking offsets or dof_length (see object_param_fields' docstring)
    allowed = {"geom_dataid", "geom_rgba", "body_pos", "body_quat", "qpos0", "qpos_spring",
               "cam_poscom0", "light_poscom0", "dof_length"}
    ignored_prefixes = ("mesh_", "name_", "names", "tex_", "mat_")
    for key in dir(base):
        if key.startswith("_") or key in fields or key.startswith(ignored_prefixes):
            continue
        a, b = getattr(base, key, None), getattr(rebuilt, key, None)
        if not isinstance(a, np.ndarray) or a.shape != b.shape or a.dtype.kind not in "fiu":
            continue
        if key.startswith("geom_") and a.ndim >= 1 and a.shape[0] == base.ngeom:
            keep = np.setdiff1d(np.arange(base.ngeom), [base.geom("object_visual").id,
                                                        base.geom("target_visual").id])
            a, b = a[keep], b[keep]
        if key.startswith("body_") and a.shape[0] == base.nbody:  # the marker is rebuilt too
            keep = np.setdiff1d(np.arange(base.nbody), [base.body("target").id])
            a, b = a[keep], b[keep]
        if key.startswith("bvh_"):  # the visual meshes' own trees are part of the mesh
            mesh_rows = np.concatenate([base.mesh_bvhadr[i] + np.arange(base.mesh_bvhnum[i])
                                        for i in range(base.nmesh)])
            keep = np.setdiff1d(np.arange(len(a)), mesh_rows)
            a, b = a[keep], b[keep]
        if not np.allclose(a, b, rtol=1e-7, atol=1e-10):
            assert key in allowed, f"{key} changes with the object but is not returned"


def test_param_fields_under_jax_vmap_match_numpy():
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    model, geoms = _adroit_scene("mug")
    mx = mjx.put_model(model)
    scales = jnp.array([0.7, 0.8, 1.0])
    frictions = jnp.array([[1.0, 0.5, 0.01], [0.5, 0.5, 0.01], [1.5, 0.4, 0.02]])
    batch = jax.vmap(lambda s, f: objects.object_param_fields(mx, geoms, s, f))(scales, frictions)
    for i in range(3):
        ref = objects.object_param_fields(model, geoms, float(scales[i]), np.asarray(frictions[i]))
        assert set(batch) == set(ref) - {"bvh_aabb", "geom_sameframe"}  # MuJoCo C only
        for key in batch:
            value = ref[key]
            np.testing.assert_allclose(np.asarray(batch[key][i]), value, rtol=2e-5, atol=1e-7,
                                       err_msg=key)
    batched = jax.vmap(lambda f: objects.apply_object_fields(mx, f))(batch)
    assert batched.geom_size.shape == (3,) + mx.geom_size.shape
    native = objects.apply_object_fields(model, ref)
    assert native is not model and native.body_mass[model.body("object").id] == pytest.approx(
        objects.object_mass("mug", 1.0))
    with pytest.raises(ValueError, match="primitive layout"):
        objects.object_param_fields(model, geoms, 0.8, name="banana")


# ----- interior points, target marker, container ---------------------------------------------

def _winding_number(points, tri):
    a, b, c = (tri[None, :, k, :] - points[:, None, :] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("nfi,nfi->nf", x, y)
    den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
    return np.arctan2(det, den).sum(1) / (2 * np.pi)


@pytest.mark.parametrize("name", ["mug", "banana"])
def test_interior_points_are_inside_and_uniform(name):
    import trimesh

    pts = objects.sample_interior_points(name, 3000, scale=SCALE, seed=1)
    assert pts.shape == (3000, 3)
    np.testing.assert_array_equal(pts, objects.sample_interior_points(name, 3000, scale=SCALE, seed=1))
    v, f = objects.aligned_mesh(name)
    tri = (v * SCALE)[f]
    assert np.all(_winding_number(pts[:120], tri) > 0.5)
    # uniform in the volume: their mean is the solid's centre of mass
    com = trimesh.Trimesh(v * SCALE, f, process=False).center_mass
    np.testing.assert_allclose(pts.mean(0), com, atol=0.002)


def test_target_marker_is_a_visual_mocap_body(plane_models):
    model, _ = plane_models["mug"]
    target = model.body("target")
    assert model.body_mocapid[target.id] == 0
    g = model.geom("target_visual")
    assert g.contype == 0 and g.conaffinity == 0
    np.testing.assert_allclose(model.body_quat[target.id], np.array((0.707, 0, 0, 0.707)) / np.linalg.norm((0.707, 0, 0, 0.707)))
    # the marker shares the object's mesh asset
    assert model.geom_dataid[g.id] == model.geom_dataid[model.geom("object_visual").id]


def test_container_mug_is_static_dexmv_build_mug():
    spec = scene.load_adroit_spec()
    scene.apply_dexmv_hand_edits(spec, variant="place")
    geoms = objects.add_container_mug(spec, scale=1.5)
    model = spec.compile()
    body = model.body("container")
    assert geoms.joint is None and model.body_weldid[body.id] == 0  # welded to the world
    assert body.pos[2] == pytest.approx(0.0813 / 2 * 1.5)
    assert len(geoms.collision_geoms) == 12 + 3 + 6
    walls = [model.geom(g) for g in geoms.collision_geoms[:12]]
    np.testing.assert_allclose(walls[0].size, np.array([0.028, 0.005, 0.08]) / 2 * 1.5)
    np.testing.assert_allclose(walls[3].pos, np.array([0.045 - 0.006, 0.0, 0.0015]) * 1.5, atol=1e-9)
    for g in geoms.collision_geoms:
        assert model.geom(g).margin == pytest.approx(0.03) and model.geom(g).gap == pytest.approx(0.03)
    from mujoco import mjx

    mjx.put_model(model)  # boxes only: MJX-compatible
    spec2 = mujoco.MjSpec()
    cyl = objects.add_container_mug(spec2, bottom="cylinder", visual=False)
    m2 = spec2.compile()
    assert m2.geom_type[m2.geom(cyl.collision_geoms[-1]).id] == mujoco.mjtGeom.mjGEOM_CYLINDER


def test_show_cli_renders_or_says_why(tmp_path):
    out = tmp_path / "clamp.png"
    env = dict(os.environ)  # whatever GL the machine offers (unset: GLFW, needs a display)
    proc = subprocess.run([sys.executable, "-m", "envs.objects", "--show", "large_clamp",
                           "--out", str(out), "--size", "120", "90"],
                          capture_output=True, text=True, env=env, timeout=120,
                          cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if proc.returncode == 0:
        import imageio.v3 as iio

        img = iio.imread(out)
        assert img.shape == (90, 360, 3) and img.std() > 5  # three views, not blank
    else:
        assert proc.returncode == 2 and "OpenGL" in proc.stderr, proc.stderr


def test_primitive_sdf_of_a_box_and_a_capsule():
    # a box rotated 90 deg about z (half extents 0.02 x 0.01 x 0.03 become 0.01 x 0.02 x 0.03)
    # beside a capsule along x at x = 0.1 (radius 0.01, half length 0.02)
    h = np.sqrt(0.5)
    prims = [objects.Primitive("box", (0.02, 0.01, 0.03), (0.0, 0.0, 0.0), (h, 0.0, 0.0, h)),
             objects.Primitive("capsule", (0.01, 0.02, 0.0), (0.1, 0.0, 0.0), (h, 0.0, h, 0.0)),
             objects.Primitive("box", (0.001,) * 3, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), parked=True)]
    points = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.05, 0.0],
                       [0.1, 0.0, 0.0], [0.15, 0.0, 0.0], [0.1, 0.03, 0.0]])
    want = [-0.01, 0.01, 0.03, -0.01, 0.02, 0.02]
    np.testing.assert_allclose(objects.primitive_sdf(points, prims), want, atol=1e-12)
    with pytest.raises(ValueError, match="parked"):
        objects.primitive_sdf(points, prims[2:])
