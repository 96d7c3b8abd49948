"""Closed-form, batched inverse kinematics of 6R arms of the UR / AUBO family (numpy).

The family: joint 2, 3 and 4 axes parallel and perpendicular to joint 1's, joint 5's axis
perpendicular to them, joint 6's parallel to them at the zero configuration and crossing joint 5's
(the wrist point). The AUBO i5 of the workcell is one. Everything is derived from the arm's own
pinocchio model (motion.ik.ArmIK) at its zero configuration -- no hand-entered DH table -- and
`AnalyticIK.for_arm` returns None for an arm outside the family, so callers keep the numerical
solver there.

Solution (product of exponentials, rotations about the zero-configuration axes):

- the wrist point W is fixed in the TCP frame, so it follows from the target pose; it depends on
  q1..q4 only, and its offset along the parallel axes is constant: two joint-1 angles;
- the orientation, rotated back by q1, is R_y(psi) R_5(q5) R_6(q6) R0: a Y-Z-Y Euler
  decomposition gives psi = q2' + q3' + q4' (the parallel joints' sum), q5 (two signs) and q6;
- W minus the last parallel link is a planar two-link problem: q2, q3 (elbow up / down), q4.

Up to 8 solutions per pose; each is checked by forward kinematics against the target (so a
degenerate case -- the wrist singularity q5 = 0, a pose out of reach -- is never reported as a
solution) and against the joint limits (with 2 pi turns where the limits allow them). ~0.1 ms for
a thousand poses, where a damped-least-squares solve of one pose costs ~1 ms: what the
augmentation's reach check (proliferate/augment.py) uses to test every corner of its boxes.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .ik import ArmIK

PARALLEL_TOL = 1e-9
VERIFY_POSITION_M = 1e-6
VERIFY_ROTATION_RAD = 1e-6
SINGULAR_SIN = 1e-6   # |sin q5| below this: the wrist singularity (a one-parameter family), not solved here


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """(...) angle (rad) of R1^T R2 for (..., 3, 3) rotations."""
    tr = np.einsum("...ij,...ij->...", R1, R2)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


class AnalyticIK:
    """All closed-form IK solutions of one arm's TCP for batches of world poses."""

    def __init__(self, ik: ArmIK, omega: np.ndarray, points: np.ndarray, M0: np.ndarray, base: np.ndarray,
                 signs: np.ndarray, params: dict):
        self.ik = ik
        self.lower, self.upper = ik.lower.copy(), ik.upper.copy()
        self.omega, self.points, self.M0 = omega, points, M0          # world, zero configuration
        self._K = np.stack([_skew(w) for w in omega])                  # (6, 3, 3)
        self._K2 = self._K @ self._K
        self.base, self.base_inv = base, np.linalg.inv(base)
        self.signs = signs                                             # joint i turns about s_i * y of the base frame
        self.p = params

    # ------------------------------------------------------------------ construction
    @classmethod
    def for_arm(cls, ik: ArmIK) -> "AnalyticIK | None":
        """The closed-form solver of an ArmIK's arm, or None when the arm is not of the family."""
        model, data = ik.model, ik.model.createData()
        if model.nq != 6:
            return None
        q0 = np.zeros(6)
        pin.forwardKinematics(model, data, q0)
        pin.updateFramePlacements(model, data)
        omega, points = [], []
        for j in range(1, 7):
            M = data.oMi[j]
            if model.joints[j].shortname() != "JointModelRZ":
                return None
            omega.append(M.rotation[:, 2].copy())
            points.append(M.translation.copy())
        omega, points = np.array(omega), np.array(points)
        M0 = data.oMf[ik.frame_id].homogeneous.copy()
        ez, eu = omega[0], omega[1]
        if abs(ez @ eu) > PARALLEL_TOL:
            return None
        for i in (2, 3, 5):
            if np.linalg.norm(np.cross(omega[i], eu)) > PARALLEL_TOL:
                return None
        if abs(omega[4] @ eu) > PARALLEL_TOL:
            return None
        ex = np.cross(eu, ez)
        base = np.eye(4)
        base[:3, :3] = np.column_stack([ex, eu, ez])
        base[:3, 3] = points[0]
        Bi = np.linalg.inv(base)
        P = points @ Bi[:3, :3].T + Bi[:3, 3]            # joint points in the base frame
        W5 = Bi[:3, :3] @ omega[4]
        signs = np.array([1.0, *(float(np.sign((Bi[:3, :3] @ omega[i])[1])) for i in (1, 2, 3)), 1.0,
                          float(np.sign((Bi[:3, :3] @ omega[5])[1]))])
        # the wrist point: where joint 5's and joint 6's axes cross (y of joint 6's axis line is free)
        # joint 6's axis is along y through P[5]; joint 5's along W5 (in the x-z plane) through P[4]
        # solve P[4] + t W5 = (P[5].x, y, P[5].z) in x and z
        A = np.array([[W5[0]], [W5[2]]])
        rhs = np.array([P[5][0] - P[4][0], P[5][2] - P[4][2]])
        t, res, *_ = np.linalg.lstsq(A, rhs, rcond=None)
        W0 = P[4] + t[0] * W5
        if abs(W0[0] - P[5][0]) > 1e-9 or abs(W0[2] - P[5][2]) > 1e-9:
            return None                                   # joint 5's and 6's axes do not cross
        if np.linalg.norm(P[0][:2]) > 1e-12:
            return None
        M0B = Bi @ M0
        w_tcp = M0B[:3, :3].T @ (W0 - M0B[:3, 3])         # the wrist point in the TCP frame
        v23, v34, v4w = P[2] - P[1], P[3] - P[2], W0 - P[3]
        beta0 = float(np.arctan2(W5[0], W5[2]))           # joint 5's axis = R_y(beta0) z
        params = dict(d=float(W0[1]), p2=P[1], v4w=v4w, w_tcp=w_tcp, R0=M0B[:3, :3], beta0=beta0,
                      a=float(np.hypot(v23[0], v23[2])), b=float(np.hypot(v34[0], v34[2])),
                      al2=float(np.arctan2(v23[0], v23[2])), al3=float(np.arctan2(v34[0], v34[2])))
        solver = cls(ik, omega, points, M0, base, signs, params)
        # self-check on a few configurations: FK -> IK must give back the configuration
        rng = np.random.default_rng(0)
        Q = rng.uniform(0.8 * ik.lower, 0.8 * ik.upper, (16, 6))
        Q[:, 4] = np.where(np.abs(np.sin(Q[:, 4])) < 0.1, 0.7, Q[:, 4])
        sols, ok = solver.solve_all(solver.fk(Q))
        err = np.where(ok, np.abs(sols - Q[:, None, :]).max(axis=-1), np.inf).min(axis=1)
        if not np.all(err < 1e-6):
            return None
        return solver

    def local(self) -> "AnalyticIK":
        """The same solver in the arm's own base frame (poses given and returned relative to it):
        arms of one robot model mounted elsewhere share it (same_as)."""
        Bi = self.base_inv
        out = AnalyticIK(self.ik, self.omega @ Bi[:3, :3].T, self.points @ Bi[:3, :3].T + Bi[:3, 3], Bi @ self.M0,
                         np.eye(4), self.signs, self.p)
        return out

    def same_as(self, other: "AnalyticIK") -> bool:
        """Whether two solvers compute the same (their kinematics, limits and base frames agree)."""
        if not (np.allclose(self.base, other.base, atol=1e-12) and np.allclose(self.omega, other.omega, atol=1e-12)
                and np.allclose(self.points, other.points, atol=1e-12) and np.allclose(self.M0, other.M0, atol=1e-12)
                and np.array_equal(self.lower, other.lower) and np.array_equal(self.upper, other.upper)
                and np.array_equal(self.signs, other.signs)):
            return False
        return all(np.allclose(self.p[k], other.p[k], atol=1e-12) for k in self.p)

    # ------------------------------------------------------------------ kinematics
    def fk(self, Q: np.ndarray) -> np.ndarray:
        """(..., 6) configurations -> (..., 4, 4) TCP poses in the world (product of exponentials)."""
        Q = np.asarray(Q, float)
        lead = Q.shape[:-1]
        T = np.broadcast_to(np.eye(4), lead + (4, 4)).copy()
        for i in range(6):
            s, c = np.sin(Q[..., i])[..., None, None], np.cos(Q[..., i])[..., None, None]
            R = np.eye(3) + s * self._K[i] + (1.0 - c) * self._K2[i]
            E = np.zeros(lead + (4, 4))
            E[..., :3, :3] = R
            E[..., :3, 3] = self.points[i] - R @ self.points[i]
            E[..., 3, 3] = 1.0
            T = T @ E
        return T @ self.M0

    # ------------------------------------------------------------------ inverse
    BRANCHES = 8

    def branch(self, T: np.ndarray, b) -> tuple[np.ndarray, np.ndarray]:
        """(..., 4, 4) world TCP poses and branch numbers b (0..7: bit 2 the joint-1 choice, bit 1 the
        sign of q5, bit 0 the elbow) -> (configuration (..., 6) wrapped to (-pi, pi], solvable (...)).
        A branch's solution moves continuously with the pose away from the singularities (joint 5 at
        0 or pi, the wrist over joint 1's axis, the arm stretched)."""
        T = np.asarray(T, float)
        b = np.broadcast_to(np.asarray(b), T.shape[:-2])
        TB = self.base_inv @ T
        R, p = TB[..., :3, :3], TB[..., :3, 3]
        pr = self.p
        W = p + R @ pr["w_tcp"]
        r = np.hypot(W[..., 0], W[..., 1])
        phi = np.arctan2(W[..., 1], W[..., 0])
        asn = np.arcsin(np.clip(pr["d"] / np.maximum(r, 1e-300), -1.0, 1.0))
        q1 = np.where(b & 4, phi - np.pi + asn, phi - asn)
        Rz = _rot_z(-q1)
        A = Rz @ R @ pr["R0"].T
        V = np.einsum("...ij,...j->...i", Rz, W)
        beta = np.where(b & 2, -1.0, 1.0) * np.arccos(np.clip(A[..., 1, 1], -1.0, 1.0))
        sb = np.sin(beta)
        good = (r >= abs(pr["d"])) & (np.abs(sb) > SINGULAR_SIN)
        sbs = np.where(good, sb, 1.0)
        alpha = np.arctan2(A[..., 2, 1] / sbs, -A[..., 0, 1] / sbs)
        gamma = np.arctan2(A[..., 1, 2] / sbs, A[..., 1, 0] / sbs)
        psi = alpha - pr["beta0"]
        q6 = self.signs[5] * (gamma + pr["beta0"])
        Pv = V - pr["p2"] - np.einsum("...ij,j->...i", _rot_y(psi), pr["v4w"])
        Px, Pz = Pv[..., 0], Pv[..., 2]
        a, bl = pr["a"], pr["b"]
        c = (Px * Px + Pz * Pz - a * a - bl * bl) / (2 * a * bl)
        good &= np.abs(c) <= 1.0
        delta = np.where(b & 1, -1.0, 1.0) * np.arccos(np.clip(c, -1.0, 1.0))
        phi1 = np.arctan2(Px, Pz) - np.arctan2(bl * np.sin(delta), a + bl * np.cos(delta))
        th2 = phi1 - pr["al2"]
        th3 = delta + pr["al2"] - pr["al3"]
        th4 = psi - th2 - th3
        q = np.stack([q1, self.signs[1] * th2, self.signs[2] * th3, self.signs[3] * th4, beta, q6], axis=-1)
        return np.mod(q + np.pi, 2 * np.pi) - np.pi, good

    def within_limits(self, Q: np.ndarray) -> np.ndarray:
        return np.all((Q >= self.lower - 1e-9) & (Q <= self.upper + 1e-9), axis=-1)

    def candidates(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 4, 4) world TCP poses -> (configurations (..., S, 6), plausible (..., S)): every
        closed-form branch (S = 8, times the 2 pi turns the limits allow; entry i is branch i % 8),
        plausible where its geometry is solvable and it lies within the joint limits (not yet
        checked by FK)."""
        sols = [self.branch(T, b) for b in range(self.BRANCHES)]
        Q = np.stack([q for q, _ in sols], axis=-2)
        valid = np.stack([g for _, g in sols], axis=-1)
        for j in range(6):                         # 2 pi turns of joints whose limits span more than a turn
            if self.upper[j] - self.lower[j] > 2 * np.pi - 1e-9:
                turned = []
                for turn in (-2 * np.pi, 2 * np.pi):
                    Qt = Q.copy()
                    Qt[..., j] += turn
                    turned.append(Qt)
                Q = np.concatenate([Q, *turned], axis=-2)
                valid = np.concatenate([valid, valid, valid], axis=-1)
        valid &= self.within_limits(Q)
        return np.clip(Q, self.lower, self.upper), valid

    def reaches(self, Q: np.ndarray, T: np.ndarray) -> np.ndarray:
        """(...) whether configurations (..., 6) put the TCP at poses (..., 4, 4) (FK check)."""
        Tq = self.fk(Q)
        T = np.asarray(T, float)
        # the rotation by the Frobenius distance (sqrt(2) x the angle for small angles): the arccos of
        # the trace is too coarse near 0 for a target whose rotation is orthonormal to only ~1e-11
        dR = np.linalg.norm((Tq[..., :3, :3] - T[..., :3, :3]).reshape(*Tq.shape[:-2], 9), axis=-1)
        return ((np.linalg.norm(Tq[..., :3, 3] - T[..., :3, 3], axis=-1) <= VERIFY_POSITION_M)
                & (dR <= np.sqrt(2.0) * VERIFY_ROTATION_RAD))

    def solve_all(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 4, 4) world TCP poses -> (solutions (..., S, 6), valid (..., S)): valid where a
        branch reaches the pose (checked by forward kinematics) within the joint limits."""
        Q, valid = self.candidates(T)
        valid &= self.reaches(Q, np.asarray(T, float)[..., None, :, :])
        return Q, valid

    def nearest(self, T: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(..., 4, 4) poses, (..., 6) references -> (the solution nearest the reference in the
        largest joint change (..., 6), that change (...) (inf without a solution), found (...)).
        Only the picked branch is checked by FK (a failing one is dropped and the next nearest
        picked), which makes this several times cheaper than solve_all."""
        T = np.asarray(T, float)
        Q, valid = self.candidates(T)
        lead = Q.shape[:-2]
        dist = np.where(valid, np.abs(Q - np.asarray(q_ref, float)[..., None, :]).max(axis=-1), np.inf)
        q = np.zeros(lead + (6,))
        d = np.full(lead, np.inf)
        todo = np.ones(lead, bool)
        for _ in range(Q.shape[-2]):
            j = np.argmin(dist, axis=-1)
            dj = np.take_along_axis(dist, j[..., None], axis=-1)[..., 0]
            todo &= np.isfinite(dj)
            if not todo.any():
                break
            qj = np.take_along_axis(Q, j[..., None, None], axis=-2)[..., 0, :]
            idx = np.nonzero(todo)
            hit = self.reaches(qj[idx], T[idx])
            sel = tuple(ix[hit] for ix in idx)
            q[sel], d[sel] = qj[sel], dj[sel]
            todo[sel] = False
            miss = tuple(ix[~hit] for ix in idx)
            dist[miss + (j[miss],)] = np.inf
            if not todo.any():
                break
        return q, d, np.isfinite(d)

    def nearest_index(self, T: np.ndarray, q_ref: np.ndarray):
        """nearest() and the candidate index of the pick (its branch: index % 8)."""
        T = np.asarray(T, float)
        Q, valid = self.candidates(T)
        dist = np.where(valid, np.abs(Q - np.asarray(q_ref, float)[..., None, :]).max(axis=-1), np.inf)
        order = np.argsort(dist, axis=-1, kind="stable")
        lead = Q.shape[:-2]
        q, d, idx = np.zeros(lead + (6,)), np.full(lead, np.inf), np.zeros(lead, int)
        todo = np.ones(lead, bool)
        for r in range(Q.shape[-2]):
            j = order[..., r]
            dj = np.take_along_axis(dist, j[..., None], axis=-1)[..., 0]
            todo &= np.isfinite(dj)
            if not todo.any():
                break
            qj = np.take_along_axis(Q, j[..., None, None], axis=-2)[..., 0, :]
            sel = np.nonzero(todo)
            hit = self.reaches(qj[sel], T[sel])
            got = tuple(ix[hit] for ix in sel)
            q[got], d[got], idx[got] = qj[got], dj[got], j[got]
            todo[got] = False
            if not todo.any():
                break
        return q, d, np.isfinite(d), idx


def _mat2quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) unit quaternions (w, x, y, z), w >= 0 (Shepperd)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    which = np.argmax(np.stack([tr, m00, m11, m22], axis=-1), axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    cands = []
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2
    cands.append(np.stack([0.25 * s, (R[..., 2, 1] - R[..., 1, 2]) / s, (R[..., 0, 2] - R[..., 2, 0]) / s,
                           (R[..., 1, 0] - R[..., 0, 1]) / s], axis=-1))
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2
    cands.append(np.stack([(R[..., 2, 1] - R[..., 1, 2]) / s, 0.25 * s, (R[..., 0, 1] + R[..., 1, 0]) / s,
                           (R[..., 0, 2] + R[..., 2, 0]) / s], axis=-1))
    s = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2
    cands.append(np.stack([(R[..., 0, 2] - R[..., 2, 0]) / s, (R[..., 0, 1] + R[..., 1, 0]) / s, 0.25 * s,
                           (R[..., 1, 2] + R[..., 2, 1]) / s], axis=-1))
    s = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2
    cands.append(np.stack([(R[..., 1, 0] - R[..., 0, 1]) / s, (R[..., 0, 2] + R[..., 2, 0]) / s,
                           (R[..., 1, 2] + R[..., 2, 1]) / s, 0.25 * s], axis=-1))
    for i, c in enumerate(cands):
        sel = which == i
        q[sel] = c[sel]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def _quat2mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


class PoseLines:
    """Batched motion.linear.PoseInterpolator: T(s) = (lerp of the positions, slerp of the
    rotations, the short way round) for (..., 4, 4) start and goal poses; s (...) in [0, 1]."""

    def __init__(self, T0: np.ndarray, T1: np.ndarray):
        T0, T1 = np.asarray(T0, float), np.asarray(T1, float)
        self.p0, self.p1 = T0[..., :3, 3], T1[..., :3, 3]
        self.q0, q1 = _mat2quat(T0[..., :3, :3]), _mat2quat(T1[..., :3, :3])
        dot = np.einsum("...i,...i->...", self.q0, q1)
        self.q1 = np.where(dot[..., None] < 0, -q1, q1)
        self.angle = 2.0 * np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
        self.length = np.linalg.norm(self.p1 - self.p0, axis=-1)

    def subset(self, idx) -> "PoseLines":
        out = PoseLines.__new__(PoseLines)
        out.p0, out.p1, out.q0, out.q1 = self.p0[idx], self.p1[idx], self.q0[idx], self.q1[idx]
        out.angle, out.length = self.angle[idx], self.length[idx]
        return out

    def __call__(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, float)
        half = 0.5 * self.angle
        small = half < 1e-9
        sh = np.where(small, 1.0, np.sin(half))
        a = np.where(small, 1.0, np.sin((1 - s) * half) / sh)
        b = np.where(small, 0.0, np.sin(s * half) / sh)
        q = a[..., None] * self.q0 + b[..., None] * self.q1
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        T = np.zeros(s.shape + (4, 4))
        T[..., :3, :3] = _quat2mat(q)
        T[..., :3, 3] = (1 - s)[..., None] * self.p0 + s[..., None] * self.p1
        T[..., 3, 3] = 1.0
        return T


__all__ = ["AnalyticIK", "PoseLines", "rotation_angle"]
