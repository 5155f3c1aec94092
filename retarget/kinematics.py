"""Jitted forward kinematics of a MuJoCo kinematic tree, analytic Jacobians, joint couplings.

The tree is read from an ``mujoco.MjModel`` once (:func:`build_tree`) and evaluated in pure
``jnp`` (:func:`forward_kinematics`), following MuJoCo's ``mj_kinematics`` exactly for hinge and
slide joints (checked against MuJoCo C in ``tests/test_retarget_kinematics.py``). Only the bodies
on the paths from the world to the requested links are computed.

:func:`joint_space` reads the fixed tendons of the model: a limited tendon over two joints with
a range narrower than ``coupling_tol`` is an exact coupling (Adroit's ``T_FFJ1c``:
0.00705 * FFJ0 - 0.00805 * FFJ1 in +-0.001 makes the distal joint follow the middle one), so the
follower joint is eliminated, ``q = offset + E @ z``, and every other limited tendon that acts on a
single free variable becomes a box limit on it.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from retarget.robots import Link

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def joint_ids(mj_model: mujoco.MjModel, names: Sequence[str]) -> list[int]:
    """Model joint ids of ``names``; raises ValueError naming the missing ones."""
    ids = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        valid = [mj_model.joint(i).name for i in range(mj_model.njnt)]
        raise ValueError(f"joints {missing} are not in the model; its joints: {valid}")
    return ids


@struct.dataclass
class KinematicTree:
    """The part of an MjModel's kinematic tree that carries the requested links.

    Attributes (arrays; ``nb`` bodies, ``nj`` joints, ``P`` points, ``nq`` robot joints):
      body_pos: ``[nb, 3]`` body position in the parent frame.
      body_rot: ``[nb, 3, 3]`` body orientation in the parent frame.
      jnt_pos: ``[nj, 3]`` joint anchor in the body frame.
      jnt_axis: ``[nj, 3]`` joint axis in the body frame.
      jnt_skew: ``[nj, 3, 3]`` skew matrix of the axis (Rodrigues).
      jnt_skew2: ``[nj, 3, 3]`` its square.
      jnt_ref: ``[nj]`` qpos0 of the joint (MuJoCo measures angles from it).
      point_offset: ``[P, 3]`` point position in its body frame.
      point_mask: ``[P, nj]`` 1 where the joint moves the point.
      body_mask: ``[nb, nj]`` 1 where the joint moves the body frame.
    Static:
      parents: local parent index of each body, -1 for the world.
      body_joints: local joint indices of each body, in MuJoCo order.
      joint_types: MuJoCo type of each joint (hinge or slide).
      joint_q: index of each tree joint in the robot ``q`` vector.
      point_body: local body index of each point.
      body_names, point_names: names, for lookups and messages.
      nq: length of the robot ``q`` vector.
    """

    body_pos: jax.Array
    body_rot: jax.Array
    jnt_pos: jax.Array
    jnt_axis: jax.Array
    jnt_skew: jax.Array
    jnt_skew2: jax.Array
    jnt_ref: jax.Array
    point_offset: jax.Array
    point_mask: jax.Array
    body_mask: jax.Array
    parents: tuple[int, ...] = struct.field(pytree_node=False)
    body_joints: tuple[tuple[int, ...], ...] = struct.field(pytree_node=False)
    joint_types: tuple[int, ...] = struct.field(pytree_node=False)
    joint_q: tuple[int, ...] = struct.field(pytree_node=False)
    point_body: tuple[int, ...] = struct.field(pytree_node=False)
    body_names: tuple[str, ...] = struct.field(pytree_node=False)
    point_names: tuple[str, ...] = struct.field(pytree_node=False)
    nq: int = struct.field(pytree_node=False)

    def body_index(self, name: str) -> int:
        if name not in self.body_names:
            raise ValueError(f"body {name!r} is not in the tree; bodies: {list(self.body_names)}")
        return self.body_names.index(name)

    def point_index(self, link: Link) -> int:
        key = f"{link.kind}:{link.name}"
        if key not in self.point_names:
            raise ValueError(f"link {key!r} is not a point of the tree; points: {list(self.point_names)}")
        return self.point_names.index(key)


def build_tree(
    mj_model: mujoco.MjModel,
    q_joints: Sequence[str],
    links: Sequence[Link],
    extra_bodies: Sequence[str] = (),
) -> KinematicTree:
    """Reads the kinematic tree that carries ``links`` from ``mj_model``.

    Args:
      mj_model: the compiled model.
      q_joints: names of the robot ``q`` joints, in ``q`` order.
      links: the points to evaluate (body origins or sites).
      extra_bodies: bodies whose frames are needed besides the links' bodies.

    Returns:
      The tree (a pytree; pass it to jitted functions as an argument).

    Raises:
      ValueError: a link is missing, or a joint on the way is not a hinge/slide of ``q_joints``.
    """
    m = mj_model
    qids = joint_ids(m, q_joints)
    q_of_joint = {j: k for k, j in enumerate(qids)}
    point_bodies, offsets, names = [], [], []
    for link in links:
        if link.kind == "site":
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, link.name)
            if sid < 0:
                raise ValueError(f"site {link.name!r} is not in the model")
            point_bodies.append(int(m.site_bodyid[sid]))
            offsets.append(np.array(m.site_pos[sid]))
        else:
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link.name)
            if bid < 0:
                raise ValueError(f"body {link.name!r} is not in the model")
            point_bodies.append(bid)
            offsets.append(np.zeros(3))
        names.append(f"{link.kind}:{link.name}")
    wanted = list(point_bodies)
    for name in extra_bodies:
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"body {name!r} is not in the model")
        wanted.append(bid)
    keep = set()
    for b in wanted:
        while b != 0:
            keep.add(b)
            b = int(m.body_parentid[b])
    bodies = sorted(keep)  # MuJoCo numbers parents before children
    local = {b: i for i, b in enumerate(bodies)}
    parents, body_joints, jtypes, jq = [], [], [], []
    jpos, jaxis, jref = [], [], []
    for b in bodies:
        p = int(m.body_parentid[b])
        parents.append(local.get(p, -1))
        mine = []
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            jt = int(m.jnt_type[j])
            jname = m.joint(j).name
            if jt not in (_HINGE, _SLIDE):
                raise ValueError(f"joint {jname!r} (body {m.body(b).name!r}) is not a hinge or slide")
            if j not in q_of_joint:
                raise ValueError(f"joint {jname!r} moves a retargeting link but is not in q_joints")
            mine.append(len(jtypes))
            jtypes.append(jt)
            jq.append(q_of_joint[j])
            jpos.append(np.array(m.jnt_pos[j]))
            jaxis.append(np.array(m.jnt_axis[j]))
            jref.append(float(m.qpos0[m.jnt_qposadr[j]]))
        body_joints.append(tuple(mine))
    nb, nj = len(bodies), len(jtypes)
    rot = np.zeros((nb, 3, 3))
    for i, b in enumerate(bodies):
        mujoco.mju_quat2Mat(rot[i].reshape(9), m.body_quat[b])
    # joints moving each body: its own and all its ancestors'
    body_mask = np.zeros((nb, nj))
    for i in range(nb):
        k = i
        while k >= 0:
            body_mask[i, list(body_joints[k])] = 1.0
            k = parents[k]
    point_local = [local[b] for b in point_bodies]
    jaxis_arr = np.array(jaxis).reshape(nj, 3)
    skew = np.stack([_skew(a) for a in jaxis_arr]) if nj else np.zeros((0, 3, 3))
    return KinematicTree(
        body_pos=jnp.asarray(np.array([m.body_pos[b] for b in bodies])),
        body_rot=jnp.asarray(rot),
        jnt_pos=jnp.asarray(np.array(jpos).reshape(nj, 3)),
        jnt_axis=jnp.asarray(jaxis_arr),
        jnt_skew=jnp.asarray(skew),
        jnt_skew2=jnp.asarray(skew @ skew),
        jnt_ref=jnp.asarray(np.array(jref)),
        point_offset=jnp.asarray(np.array(offsets).reshape(len(links), 3)),
        point_mask=jnp.asarray(body_mask[point_local]),
        body_mask=jnp.asarray(body_mask),
        parents=tuple(parents),
        body_joints=tuple(body_joints),
        joint_types=tuple(jtypes),
        joint_q=tuple(jq),
        point_body=tuple(point_local),
        body_names=tuple(m.body(b).name for b in bodies),
        point_names=tuple(names),
        nq=len(qids),
    )


@struct.dataclass
class FKResult:
    """Output of :func:`forward_kinematics` (leading batch axes when vmapped).

    Attributes:
      xpos: ``[nb, 3]`` body frame origins (world).
      xmat: ``[nb, 3, 3]`` body frame orientations (world).
      xanchor: ``[nj, 3]`` joint anchors (world).
      xaxis: ``[nj, 3]`` joint axes (world).
      points: ``[P, 3]`` the tree's points (world).
    """

    xpos: jax.Array
    xmat: jax.Array
    xanchor: jax.Array
    xaxis: jax.Array
    points: jax.Array


def forward_kinematics(tree: KinematicTree, q: jax.Array) -> FKResult:
    """Evaluates the tree at robot joint positions ``q`` ``[nq]`` (vmap for batches)."""
    xpos, xmat = [], []
    anchors: list = [None] * len(tree.joint_types)
    axes: list = [None] * len(tree.joint_types)
    for b, parent in enumerate(tree.parents):
        if parent < 0:
            pos, rot = tree.body_pos[b], tree.body_rot[b]
        else:
            pos = xpos[parent] + xmat[parent] @ tree.body_pos[b]
            rot = xmat[parent] @ tree.body_rot[b]
        for j in tree.body_joints[b]:
            angle = q[tree.joint_q[j]] - tree.jnt_ref[j]
            anchor = pos + rot @ tree.jnt_pos[j]
            axis = rot @ tree.jnt_axis[j]
            if tree.joint_types[j] == _HINGE:
                local = jnp.eye(3) + jnp.sin(angle) * tree.jnt_skew[j] + (1.0 - jnp.cos(angle)) * tree.jnt_skew2[j]
                rot = rot @ local
                pos = anchor - rot @ tree.jnt_pos[j]
            else:
                pos = pos + axis * angle
            anchors[j], axes[j] = anchor, axis
        xpos.append(pos)
        xmat.append(rot)
    xpos_a, xmat_a = jnp.stack(xpos), jnp.stack(xmat)
    body = np.asarray(tree.point_body)
    points = xpos_a[body] + jnp.einsum("pij,pj->pi", xmat_a[body], tree.point_offset)
    return FKResult(
        xpos=xpos_a,
        xmat=xmat_a,
        xanchor=jnp.stack(anchors) if anchors else jnp.zeros((0, 3)),
        xaxis=jnp.stack(axes) if axes else jnp.zeros((0, 3)),
        points=points,
    )


def _to_q_columns(tree: KinematicTree, jac: jax.Array) -> jax.Array:
    """Reorders the last (tree joint) axis of ``jac`` into robot ``q`` order."""
    order = tuple(tree.joint_q)
    if order == tuple(range(tree.nq)):
        return jac
    out = jnp.zeros(jac.shape[:-1] + (tree.nq,), jac.dtype)
    return out.at[..., np.asarray(order)].set(jac)


def point_jacobians(tree: KinematicTree, fk: FKResult, index: Sequence[int] | None = None) -> jax.Array:
    """Position Jacobians of the tree's points, ``[P, 3, nq]`` (d point / d q).

    Args:
      tree: the tree.
      fk: its forward kinematics.
      index: optional static subset of point indices (then ``[len(index), 3, nq]``).
    """
    idx = np.arange(len(tree.point_body)) if index is None else np.asarray(index)
    hinge = jnp.asarray(np.array(tree.joint_types) == _HINGE)
    lever = fk.points[idx][:, None, :] - fk.xanchor[None, :, :]  # [P, nj, 3]
    lin = jnp.where(hinge[None, :, None], jnp.cross(fk.xaxis[None], lever), fk.xaxis[None])
    lin = lin * tree.point_mask[idx][:, :, None]
    return _to_q_columns(tree, jnp.swapaxes(lin, 1, 2))


def rotation_jacobian(tree: KinematicTree, fk: FKResult, body: int) -> jax.Array:
    """Derivative of body ``body``'s world rotation, ``[3, 3, nq]`` (d xmat / d q)."""
    hinge = jnp.asarray(np.array(tree.joint_types) == _HINGE, fk.xmat.dtype)
    w = fk.xaxis * (tree.body_mask[body] * hinge)[:, None]  # [nj, 3] angular velocity per joint
    # d R / d q_j = [w_j]x R
    dR = jnp.cross(w[:, None, :], jnp.swapaxes(fk.xmat[body], 0, 1)[None, :, :])  # [nj, col, 3]
    return _to_q_columns(tree, jnp.transpose(dR, (2, 1, 0)))


def hand_frame(points: jax.Array) -> jax.Array:
    """Orthonormal hand frame from wrist, index MCP, middle MCP, ring MCP.

    The same construction is used for human keypoints and robot links, so the two frames
    correspond by construction: y runs from the wrist to the middle MCP, z is normal to the
    palm (ring->index crossed with y), x = y cross z.

    Args:
      points: ``[..., 4, 3]`` wrist, index MCP, middle MCP, ring MCP.

    Returns:
      ``[..., 3, 3]`` rotation whose columns are the frame axes (x, y, z) in the input frame.
    """
    w, i, m, l = (points[..., k, :] for k in range(4))
    y = m - w
    y = y / jnp.linalg.norm(y, axis=-1, keepdims=True)
    z = jnp.cross(i - l, y)
    z = z / jnp.linalg.norm(z, axis=-1, keepdims=True)
    x = jnp.cross(y, z)
    return jnp.stack([x, y, z], axis=-1)


@struct.dataclass
class JointSpace:
    """Free variables of the robot joints: ``q = offset + E @ z`` and box limits on ``z``.

    Attributes:
      E: ``[nq, nz]`` map from free variables to joints (1 for a free joint, the coupling ratio
        for a follower joint).
      offset: ``[nq]`` joint offsets (a coupling's mid-range).
      lower, upper: ``[nz]`` box limits on the free variables (joint and tendon limits).
      q_lower, q_upper: ``[nq]`` joint limits (``-inf``/``inf`` for unlimited joints).
    Static:
      free: ``q`` index of each free variable.
      followers: ``(follower q index, leader q index, ratio)`` per coupling.
      tendon_limits: names of the tendons turned into box limits.
    """

    E: jax.Array
    offset: jax.Array
    lower: jax.Array
    upper: jax.Array
    q_lower: jax.Array
    q_upper: jax.Array
    free: tuple[int, ...] = struct.field(pytree_node=False)
    followers: tuple[tuple[int, int, float], ...] = struct.field(pytree_node=False)
    tendon_limits: tuple[str, ...] = struct.field(pytree_node=False)

    def to_q(self, z: jax.Array) -> jax.Array:
        """``[..., nz]`` free variables -> ``[..., nq]`` joint positions."""
        return self.offset + z @ self.E.T

    def from_q(self, q: jax.Array) -> jax.Array:
        """Least-squares free variables of ``[..., nq]`` joints (exact when q respects couplings)."""
        pinv = jnp.linalg.pinv(self.E)
        return (q - self.offset) @ pinv.T

    def project(self, q: jax.Array) -> jax.Array:
        """Nearest (least squares) coupled joint vector inside the limits, ``[..., nq]``."""
        return self.to_q(jnp.clip(self.from_q(q), self.lower, self.upper))


def joint_space(mj_model: mujoco.MjModel, q_joints: Sequence[str], coupling_tol: float = 0.005) -> JointSpace:
    """Reads joint limits and fixed-tendon couplings/limits of the ``q`` joints.

    Raises:
      ValueError: a limited tendon mixes ``q`` joints with other joints, or limits a combination
        of several free variables (not expressible as a box).
    """
    m = mj_model
    qids = joint_ids(m, q_joints)
    nq = len(qids)
    q_of_joint = {j: k for k, j in enumerate(qids)}
    lo = np.full(nq, -np.inf)
    hi = np.full(nq, np.inf)
    for k, j in enumerate(qids):
        if m.jnt_limited[j]:
            lo[k], hi[k] = m.jnt_range[j]
    tendons = []
    for t in range(m.ntendon):
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        types = [int(m.wrap_type[adr + i]) for i in range(num)]
        if any(tp != int(mujoco.mjtWrap.mjWRAP_JOINT) for tp in types):
            continue  # spatial tendons do not constrain joints linearly
        joints = [int(m.wrap_objid[adr + i]) for i in range(num)]
        coefs = [float(m.wrap_prm[adr + i]) for i in range(num)]
        inside = [j in q_of_joint for j in joints]
        if not any(inside) or not m.tendon_limited[t]:
            continue
        if not all(inside):
            raise ValueError(f"tendon {m.tendon(t).name!r} couples q joints with other joints")
        tendons.append((m.tendon(t).name, [q_of_joint[j] for j in joints], coefs, tuple(m.tendon_range[t])))

    followers: list[tuple[int, int, float]] = []
    offset = np.zeros(nq)
    follower_of: dict[int, tuple[int, float]] = {}
    rest = []
    for name, ks, coefs, (rlo, rhi) in tendons:
        if len(ks) == 2 and rhi - rlo < coupling_tol:
            a, b = ks
            ja, jb = qids[a], qids[b]
            # the follower is the distal joint: its body descends from the other's
            bb, is_desc = int(m.jnt_bodyid[jb]), False
            while bb != 0:
                if bb == int(m.jnt_bodyid[ja]):
                    is_desc = True
                    break
                bb = int(m.body_parentid[bb])
            f, l = (b, a) if is_desc else (a, b)
            cf, cl = (coefs[1], coefs[0]) if is_desc else (coefs[0], coefs[1])
            ratio = -cl / cf
            offset[f] = 0.5 * (rlo + rhi) / cf
            followers.append((f, l, ratio))
            follower_of[f] = (l, ratio)
        else:
            rest.append((name, ks, coefs, (rlo, rhi)))
    if any(l in follower_of for l, _ in follower_of.values()):
        raise ValueError("chained tendon couplings are not supported")
    free = [k for k in range(nq) if k not in follower_of]
    col = {k: c for c, k in enumerate(free)}
    E = np.zeros((nq, len(free)))
    for k in free:
        E[k, col[k]] = 1.0
    for f, (l, ratio) in follower_of.items():
        E[f, col[l]] = ratio
    # box limits on z: each joint row of E touches one free variable
    zlo = np.full(len(free), -np.inf)
    zhi = np.full(len(free), np.inf)

    def _bound(row: np.ndarray, const: float, rlo: float, rhi: float, what: str) -> None:
        nz = np.flatnonzero(np.abs(row) > 1e-12)
        if len(nz) == 0:
            if not rlo - 1e-12 <= const <= rhi + 1e-12:
                raise ValueError(f"{what}: violated by every configuration")
            return
        if len(nz) > 1:
            raise ValueError(f"{what} limits a combination of {len(nz)} free joints; only box limits are supported")
        c = nz[0]
        a, b = (rlo - const) / row[c], (rhi - const) / row[c]
        zlo[c] = max(zlo[c], min(a, b))
        zhi[c] = min(zhi[c], max(a, b))

    for k in range(nq):
        _bound(E[k], offset[k], lo[k], hi[k], f"joint {q_joints[k]!r}")
    used = []
    for name, ks, coefs, (rlo, rhi) in rest:
        row = sum(c * E[k] for k, c in zip(ks, coefs))
        const = sum(c * offset[k] for k, c in zip(ks, coefs))
        _bound(row, const, rlo, rhi, f"tendon {name!r}")
        used.append(name)
    if np.any(zlo > zhi):
        raise ValueError("joint and tendon limits leave an empty range for some joint")
    return JointSpace(
        E=jnp.asarray(E),
        offset=jnp.asarray(offset),
        lower=jnp.asarray(zlo),
        upper=jnp.asarray(zhi),
        q_lower=jnp.asarray(lo),
        q_upper=jnp.asarray(hi),
        free=tuple(free),
        followers=tuple(followers),
        tendon_limits=tuple(used),
    )
