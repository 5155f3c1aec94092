"""DexMV-style per-frame NLopt SLSQP retargeting on MuJoCo C: the speed/quality baseline.

Same objective, robot model, joint space (couplings, limits) and q0 as the Gauss-Newton solver
(:func:`retarget.solver.frame_objective`), solved frame by frame with NLopt ``LD_SLSQP``,
warm-started from the previous frame, with analytic gradients from MuJoCo C (``mj_jac`` on
``mj_kinematics`` + ``mj_comPos``) and ``ftol_abs`` = 1e-6, as DexMV / dex-retargeting do.
Needs the ``[bench]`` extra (``nlopt``).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from retarget.problem import RetargetProblem


class SLSQPRetargeter:
    """Per-frame SLSQP on MuJoCo C. Not jittable: the reference implementation to beat.

    Args:
      mj_model: the same model the problem was built from.
      problem: the retargeting problem (objective, weights, joint space).
      ftol_abs: NLopt absolute objective tolerance (DexMV / dex-retargeting: 1e-6).
      max_eval: cap on objective evaluations per frame (a safety net, not a budget).
    """

    def __init__(self, mj_model: mujoco.MjModel, problem: RetargetProblem, ftol_abs: float = 1e-6, max_eval: int = 500):
        import nlopt  # optional [bench] dependency

        self._nlopt = nlopt
        self.m = mj_model
        self.d = mujoco.MjData(mj_model)
        self.problem = problem
        self.ftol_abs = ftol_abs
        self.max_eval = max_eval
        sp = problem.space
        self.E = np.asarray(sp.E, np.float64)
        self.offset = np.asarray(sp.offset, np.float64)
        self.lower = np.asarray(sp.lower, np.float64)
        self.upper = np.asarray(sp.upper, np.float64)
        self.free = np.flatnonzero(self.upper > self.lower)  # held variables are not optimised
        qadr = []
        for name in problem.robot.joints:
            jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
            qadr.append(int(mj_model.jnt_qposadr[jid]))
        self.qadr = np.asarray(qadr)
        self.dadr = np.asarray([int(mj_model.jnt_dofadr[mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n)]) for n in problem.robot.joints])
        names = problem.tree.point_names
        self.points = []  # (kind, id) per tree point
        for key in names:
            kind, name = key.split(":", 1)
            if kind == "site":
                self.points.append(("site", mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, name)))
            else:
                self.points.append(("body", mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, name)))
        self.task = np.asarray(problem.task_points)
        self.origin = np.asarray(problem.origin_points)
        self.used = sorted(set(self.task.tolist()) | set(o for o in self.origin.tolist() if o >= 0) | {problem.palm_point})
        self.palm_body_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, problem.robot.palm)
        self.delta = float(problem.huber_delta)
        self.alpha = float(problem.alpha)
        self.wp = float(problem.wrist_pos_weight)
        self.wr = float(problem.wrist_rot_weight)
        self._jp = np.zeros((3, mj_model.nv))
        self._jr = np.zeros((3, mj_model.nv))
        self.evaluations = 0

    def _points_and_jacobians(self, z: np.ndarray):
        m, d = self.m, self.d
        q = self.offset + self.E @ z
        d.qpos[self.qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        pos, jac = {}, {}
        for k in self.used:
            kind, oid = self.points[k]
            if kind == "site":
                pos[k] = d.site_xpos[oid].copy()
                mujoco.mj_jacSite(m, d, self._jp, None, oid)
            else:
                pos[k] = d.xpos[oid].copy()
                mujoco.mj_jacBody(m, d, self._jp, None, oid)
            jac[k] = self._jp[:, self.dadr] @ self.E
        return q, pos, jac

    def objective(self, z: np.ndarray, grad: np.ndarray, target, z_prev: np.ndarray, temporal: float):
        """f(z) and (in place) its gradient; the same function as ``frame_objective``."""
        self.evaluations += 1
        q, pos, jac = self._points_and_jacobians(z)
        n = len(self.task)
        f = 0.0
        g = np.zeros_like(z)
        vecs, errs = target
        for i in range(n):
            t, o = self.task[i], self.origin[i]
            v = pos[t] - (pos[o] if o >= 0 else 0.0)
            J = jac[t] - (jac[o] if o >= 0 else 0.0)
            r = v - vecs[i]
            dist = float(np.sqrt(r @ r))
            if dist < self.delta:
                f += 0.5 * dist * dist / self.delta
                g += (J.T @ r) / self.delta / n
            else:
                f += dist - 0.5 * self.delta
                g += (J.T @ r) / dist / n
        f /= n
        if self.problem.use_wrist:
            wpos, wrot = errs
            dp = pos[self.problem.palm_point] - wpos
            R = self.d.xmat[self.palm_body_id].reshape(3, 3)
            dR = R - wrot
            mujoco.mj_jacBody(self.m, self.d, None, self._jr, self.palm_body_id)
            Jw = self._jr[:, self.dadr] @ self.E  # [3, nz] angular
            f += self.wp * float(dp @ dp) + self.wr * float(np.sum(dR * dR))
            g += 2.0 * self.wp * (jac[self.problem.palm_point].T @ dp)
            # d R / d z_k = [w_k]x R  ->  <dR, [w_k]x R> = w_k . (sum_c R_c x dR_c)
            g += 2.0 * self.wr * (Jw.T @ np.cross(R.T, dR.T).sum(0))
        dq = self.E @ (z - z_prev)
        f += self.alpha * temporal * float(dq @ dq)
        g += 2.0 * self.alpha * temporal * (self.E.T @ dq)
        if grad.size > 0:
            grad[:] = g[self.free]
        return f

    def solve_sequence(self, targets, z0: np.ndarray, mask: np.ndarray | None = None):
        """Solves ``T`` frames in order.

        Args:
          targets: ``FrameTargets`` with a leading ``[T]`` axis (numpy-convertible).
          z0: ``[nz]`` start of the first frame.
          mask: optional ``[T]``; invalid frames hold the previous solution.

        Returns:
          ``(z [T, nz], info)`` with ``info`` = dict of ``seconds``, ``evaluations`` ``[T]``,
          ``objective`` ``[T]``.
        """
        nlopt = self._nlopt
        vecs = np.asarray(targets.vectors, np.float64)
        wpos = np.asarray(targets.wrist_pos, np.float64)
        wrot = np.asarray(targets.wrist_rot, np.float64)
        T = vecs.shape[0]
        mask = np.ones(T, bool) if mask is None else np.asarray(mask, bool)
        z = np.clip(np.asarray(z0, np.float64), self.lower, self.upper)
        out = np.zeros((T, z.shape[0]))
        evals = np.zeros(T, int)
        objective = np.zeros(T)
        started = False
        start = time.perf_counter()
        for t in range(T):
            if not mask[t]:
                out[t] = z
                continue
            z_prev = z.copy()
            temporal = 1.0 if started else 0.0
            full = z.copy()
            opt = nlopt.opt(nlopt.LD_SLSQP, len(self.free))
            opt.set_lower_bounds(self.lower[self.free].tolist())
            opt.set_upper_bounds(self.upper[self.free].tolist())
            opt.set_ftol_abs(self.ftol_abs)
            opt.set_maxeval(self.max_eval)

            best = [np.inf, None]

            def fun(x, grad, _t=t, _prev=z_prev, _temporal=temporal):
                full[self.free] = x
                f = self.objective(full, grad, (vecs[_t], (wpos[_t], wrot[_t])), _prev, _temporal)
                if f < best[0]:
                    best[0], best[1] = f, np.array(x)
                return f

            opt.set_min_objective(fun)
            before = self.evaluations
            try:
                opt.optimize(np.clip(z[self.free], self.lower[self.free], self.upper[self.free]))
            except nlopt.RoundoffLimited:
                pass  # SLSQP can stop on roundoff next to the optimum; the best iterate is kept
            z = z.copy()
            z[self.free] = best[1]
            objective[t] = best[0]
            evals[t] = self.evaluations - before
            out[t] = z
            started = True
        return out, {"seconds": time.perf_counter() - start, "evaluations": evals, "objective": objective}
