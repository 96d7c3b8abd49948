"""Per-arm IK on the pinocchio model (closed form and damped least squares): accuracy, joint limits, seeds, failure
reports, and the reachable table region with the gripper pointing down."""
from __future__ import annotations

import numpy as np
import pytest

from yoto_pipeline.motion import MotionError, down_pose, pose_error


@pytest.mark.parametrize("arm", ["L", "R"])
def test_reaches_random_reachable_targets_within_tolerance_and_limits(cell, solvers, arm):
    ik = solvers[arm]
    rng = np.random.default_rng(7 + (arm == "R"))
    tol_p, tol_r = cell.motion.ik_position_tol_m, cell.motion.ik_rotation_tol_deg
    solved = 0
    for _ in range(20):
        q_true = ik.random_configuration(rng)
        target = ik.fk(q_true)
        res = ik.solve(target, q_seed=ik.random_configuration(rng), rng=rng)
        if not res.success:
            assert res.q is None and res.reason in ("unreachable", "not_converged")
            continue
        solved += 1
        ep, er = pose_error(ik.fk(res.q), target)
        assert ep <= tol_p and er <= tol_r
        assert res.position_error_m == pytest.approx(ep, abs=1e-9)
        assert ik.within_limits(res.q)
    assert solved >= 19, f"only {solved}/20 reachable targets solved"


@pytest.mark.parametrize("closed_form", [True, False])
def test_returns_the_solution_closest_to_the_seed(cell, closed_form):
    """Closed form (every branch at once) and damped least squares (seeded descents) alike."""
    from yoto_pipeline.motion.ik import ArmIK
    ik = ArmIK(cell.robot, cell.arms["L"], cell.motion, "L", closed_form=closed_form)
    assert (ik.closed_form() is not None) == closed_form
    target = down_pose([0.05, 0.1, 0.15])
    sols = []
    rng = np.random.default_rng(3)
    for _ in range(30):
        q, ep, er, _ = ik._descend(target, ik.random_configuration(rng))
        if ep < 1e-5 and er < 1e-4 and not any(np.abs(q - s).max() < 1e-2 for s in sols):
            sols.append(q)
    assert len(sols) >= 2, "the target should have several IK branches"
    for s in sols[:4]:
        seed = np.clip(s + 0.05, ik.lower, ik.upper)
        res = ik.solve(target, q_seed=seed)
        assert res.success
        assert np.abs(res.q - s).max() < 1e-3, "the solution next to the seed was not chosen"
        assert res.seed == ("closed_form" if closed_form else "current")


def test_the_closed_form_agrees_with_the_numerical_search(cell):
    """On random reachable targets the closed form returns the numerical solver's answer (the same
    branch, to its tolerance) or one nearer the seed that the seeds missed, and every branch."""
    from yoto_pipeline.motion.ik import ArmIK
    exact = ArmIK(cell.robot, cell.arms["R"], cell.motion, "R")
    numeric = ArmIK(cell.robot, cell.arms["R"], cell.motion, "R", closed_form=False)
    rng = np.random.default_rng(11)
    same = 0
    for i in range(60):
        q = numeric.random_configuration(rng)
        target = numeric.fk(q)
        seed = np.clip(q + rng.normal(0.0, 0.3, 6), numeric.lower, numeric.upper)
        a, b = exact.solve(target, q_seed=seed), numeric.solve(target, q_seed=seed, rng=np.random.default_rng(i))
        if not b.success:
            continue
        assert a.success and a.position_error_m < 1e-6 and a.solutions >= b.solutions
        if np.abs(a.q - b.q).max() < 0.02:
            same += 1
        else:
            assert np.linalg.norm(a.q - seed) < np.linalg.norm(b.q - seed)
    assert same >= 50


def test_near_seed_gives_a_nearby_solution_and_is_deterministic(solvers):
    ik = solvers["R"]
    q0 = np.radians([10, 20, 110, 30, 90, 0])
    target = ik.fk(q0 + np.radians([2, -3, 4, 1, -2, 5]))
    a = ik.solve(target, q_seed=q0)
    b = ik.solve(target, q_seed=q0)
    assert a.success and np.array_equal(a.q, b.q)
    assert np.abs(a.q - q0).max() < np.radians(10)


def test_reports_failure_instead_of_a_wrong_pose(solvers):
    ik = solvers["L"]
    far = down_pose([0.0, -0.6, 0.1])  # 1.15 m from the L base: beyond the 0.89 m reach
    res = ik.solve(far)
    assert not res.success and res.q is None
    assert res.reason == "unreachable"
    assert res.position_error_m > 0.1
    assert ik.within_limits(res.best_q)
    with pytest.raises(MotionError) as info:
        ik.solve_or_raise(far, keyframe=4)
    assert info.value.keyframe == 4 and info.value.arm == "L"
    assert "keyframe 4" in str(info.value) and "arm L" in str(info.value)


def test_joint_limits_are_respected_even_when_the_target_needs_more(cell, solvers):
    """A wrist-3 twist beyond its +-175 deg range: the exact pose is out of range, so the solver
    must either find another branch within the limits or report failure -- never exceed them."""
    ik = solvers["L"]
    q = np.radians([10, 20, 110, 30, 90, 170])
    target = ik.fk(q)
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    twist = np.eye(4)
    twist[:2, :2] = [[c, -s], [s, c]]
    res = ik.solve(target @ twist, q_seed=q)  # would need wrist3 = 190 deg on this branch
    if res.success:
        assert ik.within_limits(res.q)
        assert pose_error(ik.fk(res.q), target @ twist)[0] <= cell.motion.ik_position_tol_m
    else:
        assert ik.within_limits(res.best_q)


def test_rejects_a_malformed_target(solvers):
    bad = np.eye(4)
    bad[:3, :3] *= 2.0
    with pytest.raises(MotionError):
        solvers["L"].solve(bad)


def _reachable_down(ik, p) -> bool:
    """Reachable with the gripper pointing down, the jaw along x and along y (either direction of
    the symmetric jaw)."""
    for yaw in (0.0, np.pi / 2):
        if not any(ik.solve(down_pose(p, yaw + flip), first_success=True).success for flip in (0.0, np.pi)):
            return False
    return True


def test_reachable_table_region_with_the_gripper_down(cell, solvers):
    """Measured (2.5 cm-5 cm grids, see the workcell notes): each arm reaches, gripper down, every
    point of x in [-0.25, 0.3] at heights 0.02-0.3 m whose horizontal distance from its base is at
    most 0.75 m (its own half and past the centre line: y up to +-0.2 m on the far side at 0.3 m
    height, +-0.25 m at 0.02 m); together the two arms reach the whole region
    x in [-0.25, 0.3], y in [-0.3, 0.3]. Points beyond 0.9 m are reported unreachable."""
    xs = np.linspace(-0.25, 0.3, 5)
    ys = np.linspace(-0.3, 0.3, 7)
    zs = (0.02, 0.15, 0.3)
    for arm, ik in solvers.items():
        base = np.array(cell.arms[arm].base_xyz)
        missed = []
        for x in xs:
            for y in ys:
                if np.hypot(x - base[0], y - base[1]) > 0.75:
                    continue
                for z in zs:
                    if not _reachable_down(ik, [x, y, z]):
                        missed.append((round(x, 3), round(y, 3), z))
        assert not missed, f"arm {arm} cannot reach (gripper down): {missed}"
    # the far corners (0.90 m from the base) are beyond reach
    for arm, far in (("L", [0.3, -0.3, 0.3]), ("R", [0.3, 0.3, 0.3])):
        assert not solvers[arm].solve(down_pose(far), first_success=True).success
