"""Closed-form IK of the UR / AUBO family (motion/analytic_ik.py) against the pinocchio model and
the numerical solver, and the batched reach tests of the augmentation built on it."""
from __future__ import annotations

import numpy as np
import pytest

from yoto_pipeline.motion import down_pose, pose_error
from yoto_pipeline.motion.analytic_ik import AnalyticIK, PoseLines
from yoto_pipeline.motion.ik import ArmIK
from yoto_pipeline.motion.linear import PoseInterpolator
from yoto_pipeline.proliferate.augment import ReachCheck, _line_ok, _solutions


@pytest.mark.parametrize("arm", ["L", "R"])
def test_forward_kinematics_and_every_configuration_recovered(solvers, arm):
    ik = solvers[arm]
    aik = AnalyticIK.for_arm(ik)
    assert aik is not None                     # the workcell's AUBO i5 is of the family
    rng = np.random.default_rng(3)
    Q = rng.uniform(ik.lower, ik.upper, (400, 6))
    T = aik.fk(Q)
    assert max(np.abs(T[i] - ik.fk(Q[i])).max() for i in range(0, 400, 20)) < 1e-12
    sols, valid = aik.solve_all(T)
    assert valid.any(axis=1).all()
    for i in range(400):
        for q in sols[i][valid[i]]:            # every reported solution reaches the pose, within the limits
            ep, er = pose_error(ik.fk(q), T[i])
            assert ep < 1e-9 and er < 1e-4 and ik.within_limits(q)   # er: degrees, arccos-limited
    err = np.where(valid, np.abs(sols - Q[:, None]).max(axis=-1), np.inf).min(axis=1)
    singular = np.abs(np.sin(Q[:, 4])) < 1e-3     # the wrist singularity is a family, not solved in closed form
    assert (err[~singular] < 1e-8).all()


def test_numerical_solutions_are_among_the_closed_form_ones(solvers):
    ik = solvers["L"]
    aik = AnalyticIK.for_arm(ik)
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(30):
        q = rng.uniform(0.9 * ik.lower, 0.9 * ik.upper)
        T = ik.fk(q)
        res = ik.solve(T, q_seed=q + rng.normal(0.0, 0.3, 6))
        assert res.success
        sols, valid = aik.solve_all(T[None])
        for alt in res.alternatives:
            assert np.abs(sols[0][valid[0]] - alt).max(axis=1).min() < 1e-3   # the DLS tolerance
            found += 1
    assert found >= 30


def test_out_of_reach_has_no_solution(solvers):
    aik = AnalyticIK.for_arm(solvers["L"])
    far = down_pose([0.0, -0.6, 0.1])           # 1.15 m from the L base: beyond the 0.89 m reach
    assert not aik.solve_all(far[None])[1].any()
    q, d, found = aik.nearest(far[None], solvers["L"].home[None])
    assert not found[0] and np.isinf(d[0])


def test_an_arm_outside_the_family_keeps_the_numerical_solver(cell):
    robot = cell.robot.model_copy(deep=True)
    j = robot.joints[3]
    robot.joints[3] = j.model_copy(update={"origin_rpy": [j.origin_rpy[0] + 0.3, j.origin_rpy[1], j.origin_rpy[2]]})
    ik = ArmIK(robot, cell.arms["L"], cell.motion, arm="L")
    assert AnalyticIK.for_arm(ik) is None
    check = ReachCheck({"L": ik, "R": ArmIK(robot, cell.arms["R"], cell.motion, arm="R")})
    assert check.shared is None                 # the reach tests then run the numerical checks


def test_pose_lines_are_the_pose_interpolator(solvers):
    rng = np.random.default_rng(2)
    aik = AnalyticIK.for_arm(solvers["L"])
    T0 = aik.fk(rng.uniform(-2, 2, (20, 6)))
    T1 = aik.fk(rng.uniform(-2, 2, (20, 6)))
    lines = PoseLines(T0, T1)
    for s in (0.0, 0.37, 1.0):
        ref = np.stack([PoseInterpolator(a, b)(s) for a, b in zip(T0, T1)])
        assert np.abs(lines(np.full(20, s)) - ref).max() < 1e-12
    assert np.allclose(lines.angle, [PoseInterpolator(a, b).angle for a, b in zip(T0, T1)], atol=1e-12)


def test_batched_reach_tests_agree_with_the_numerical_ones(solvers):
    """IK existence and the held-line test of the reach check, in closed form and batched over both
    arms, give what the one-pose-at-a-time numerical checks give on moves they agree are clear-cut:
    short lifts and pushes from reachable grasps (followable), moves out of reach (not)."""
    check = ReachCheck(solvers)
    assert check.shared is not None
    rng = np.random.default_rng(11)
    arms, T0s, T1s, seeds = [], [], [], []
    for i, a in enumerate(("L", "R")):
        ik = solvers[a]
        for k in range(6):
            p = np.array([rng.uniform(-0.25, 0.05), (0.3 if a == "L" else -0.3) + rng.uniform(-0.1, 0.1),
                          rng.uniform(0.05, 0.2)])
            T0 = down_pose(p, rng.uniform(-1.0, 1.0))
            res = ik.solve(T0)
            assert res.success
            T1 = T0.copy()
            T1[:3, 3] += [0.0, 0.0, 0.06] if k % 3 else [0.0, 0.0, 1.2]   # a lift, or out of reach
            if k % 3 == 1:
                T1[:3, 3] += [0.03, 0.0, 0.0]
            arms.append(i)
            T0s.append(T0)
            T1s.append(T1)
            seeds.append(res.q)
    arms, T0s, T1s, seeds = np.array(arms), np.stack(T0s), np.stack(T1s), np.stack(seeds)
    fast = check.lines_ok(arms, T0s, T1s, seeds)
    slow = np.array([_line_ok(solvers["LR"[i]], a, b, q) for i, a, b, q in zip(arms, T0s, T1s, seeds)])
    assert np.array_equal(fast, slow) and fast.sum() == 8
    reach = check.reachable(arms, T1s, seeds)
    slow_reach = np.array([len(_solutions(solvers["LR"[i]], t, q)) > 0 for i, t, q in zip(arms, T1s, seeds)])
    assert np.array_equal(reach, slow_reach)
