"""ruckig joint trajectories: time-optimal within the workcell's scaled limits, rest to rest on the
straight joint-space segment, and time-scaled to arrive together."""
from __future__ import annotations

import numpy as np
import pytest

from yoto_pipeline.motion import JointLimits, MotionError, plan_joint_trajectory, synchronize

DT = 0.002


@pytest.fixture(scope="module")
def limits(cell):
    return JointLimits.from_workcell(cell)


def test_limits_are_the_workcell_maxima_times_the_scales(cell, limits):
    j = cell.robot.joints[0]
    m = cell.motion
    assert limits.velocity[0] == pytest.approx(np.radians(j.max_velocity_deg_s) * m.velocity_scale)
    assert limits.acceleration[0] == pytest.approx(np.radians(j.max_acceleration_deg_s2) * m.acceleration_scale)
    assert limits.jerk[0] == pytest.approx(np.radians(j.max_jerk_deg_s3) * m.jerk_scale)
    assert limits.upper[0] == pytest.approx(np.radians(j.limit_deg[1]))


def _derivatives(traj):
    times, Q, V = traj.sample(DT)
    A = np.diff(V, axis=0) / DT
    J = np.diff(A, axis=0) / DT
    return times, Q, V, A, J


def test_rest_to_rest_within_limits_and_time_optimal(limits):
    rng = np.random.default_rng(11)
    for _ in range(5):
        q0 = rng.uniform(limits.lower, limits.upper) * 0.6
        q1 = rng.uniform(limits.lower, limits.upper) * 0.6
        traj = plan_joint_trajectory(q0, q1, limits)
        times, Q, V, A, J = _derivatives(traj)
        assert times[-1] == pytest.approx(traj.duration)
        assert np.allclose(Q[-1], q1, atol=1e-9) and np.allclose(V[-1], 0, atol=1e-9)
        q_start, v_start, _ = traj.at(0.0)
        assert np.allclose(q_start, q0) and np.allclose(v_start, 0)
        assert (np.abs(V) <= limits.velocity * (1 + 1e-6)).all()
        assert (np.abs(A) <= limits.acceleration * (1 + 1e-3)).all()
        assert (np.abs(J) <= limits.jerk * (1 + 1e-3)).all()
        # time-optimal: as long as the slowest joint alone needs (one joint at its limits)
        slowest = max(plan_joint_trajectory(np.where(np.arange(6) == i, q1, q0), q0, limits).duration
                      for i in range(6))
        assert traj.duration == pytest.approx(slowest, rel=1e-6)
        # the straight joint-space segment: every joint at the same fraction of its move
        frac = (Q - q0) / (q1 - q0)
        assert np.abs(frac - frac[:, :1]).max() < 1e-6


def test_some_joint_reaches_its_velocity_limit_on_a_long_move(limits):
    q0 = np.zeros(6)
    q1 = np.radians([150, 0, 0, 0, 0, 0])
    traj = plan_joint_trajectory(q0, q1, limits)
    _, _, V, _, _ = _derivatives(traj)
    assert np.abs(V[:, 0]).max() == pytest.approx(limits.velocity[0], rel=1e-6)


def test_synchronize_scales_the_faster_move_to_arrive_together(limits):
    slow = plan_joint_trajectory(np.zeros(6), np.radians([90, 40, 0, 0, 0, 0]), limits)
    fast = plan_joint_trajectory(np.zeros(6), np.radians([10, 0, 5, 0, 0, 0]), limits)
    assert fast.duration < slow.duration
    both = synchronize({"L": slow, "R": fast})
    assert both["L"].duration == pytest.approx(slow.duration)
    assert both["R"].duration == pytest.approx(slow.duration)
    scale = slow.duration / fast.duration
    for s in (0.1, 0.37, 0.8):
        q_scaled, v_scaled, a_scaled = both["R"].at(s * both["R"].duration)
        q_orig, v_orig, a_orig = fast.at(s * fast.duration)
        assert np.allclose(q_scaled, q_orig)       # same path
        assert np.allclose(v_scaled, v_orig / scale)
        assert np.allclose(a_scaled, a_orig / scale ** 2)
    q_end, v_end, _ = both["R"].at(both["R"].duration)
    assert np.allclose(q_end, np.radians([10, 0, 5, 0, 0, 0])) and np.allclose(v_end, 0)
    with pytest.raises(MotionError):
        slow.scaled_to(fast.duration)


def test_zero_move_and_invalid_inputs(limits):
    q = np.radians([10, 20, 30, 40, 50, 60])
    still = plan_joint_trajectory(q, q, limits)
    assert still.duration == 0.0
    times, Q, _ = still.sample(DT)
    assert np.allclose(Q, q)
    with pytest.raises(MotionError, match="joint limits"):
        plan_joint_trajectory(q, np.radians([200, 0, 0, 0, 0, 0]), limits)
    with pytest.raises(MotionError):
        plan_joint_trajectory(q[:5], q[:5], limits)


def test_path_samples_bound_the_joint_step(limits):
    traj = plan_joint_trajectory(np.zeros(6), np.radians([120, -60, 30, 0, 90, 0]), limits)
    times, Q = traj.path_samples(0.01)
    assert times[0] == 0 and times[-1] == pytest.approx(traj.duration)
    assert np.abs(np.diff(Q, axis=0)).max() <= 0.01 + 1e-12


# ------------------------------------------------------------------------------ straight TCP lines

def test_linear_move_keeps_the_tcp_on_the_segment_within_the_joint_limits(cell, limits):
    from yoto_pipeline.motion import arm_solvers, down_pose, plan_linear
    ik = arm_solvers(cell)["L"]
    T0 = down_pose([0.0, 0.15, 0.05])
    q0 = ik.solve(T0).q
    T1 = down_pose([0.08, 0.1, 0.2], np.radians(40))
    traj = plan_linear({"L": (ik, T0, T1, q0)}, limits)["L"]
    times, Q, V = traj.sample(DT)
    assert np.allclose(traj.at(0.0)[0], q0) and np.allclose(ik.fk(Q[-1]), T1, atol=1e-4)
    p0, p1 = T0[:3, 3], T1[:3, 3]
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    worst = 0.0
    for q in Q[::10]:
        p = ik.fk(q)[:3, 3] - p0
        worst = max(worst, float(np.linalg.norm(p - np.dot(p, axis) * axis)))
    assert worst < 1e-3, f"the TCP left the line by {worst * 1e3:.2f} mm"
    assert (np.abs(V) <= limits.velocity * 1.02).all()
    assert np.abs(V[-1]).max() < 1e-6


def test_two_arms_holding_one_object_keep_their_relative_pose(cell, limits):
    from yoto_pipeline.motion import arm_solvers, down_pose, plan_linear
    S = arm_solvers(cell)
    TL0, TR0 = down_pose([0.0, 0.08, 0.1], 0.0), down_pose([0.0, -0.08, 0.1], np.pi)
    lift = np.eye(4)
    lift[:3, 3] = [0.05, 0.0, 0.12]
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    lift[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]  # turn the held object 20 deg about z while lifting
    TL1, TR1 = lift @ TL0, lift @ TR0
    plans = plan_linear({"L": (S["L"], TL0, TL1, S["L"].solve(TL0).q), "R": (S["R"], TR0, TR1, S["R"].solve(TR0).q)},
                        limits, coupled=("L", "R"))
    assert plans["L"].duration == plans["R"].duration
    rel0 = np.linalg.inv(TL0) @ TR0
    for t in np.linspace(0, plans["L"].duration, 9):
        TL = S["L"].fk(plans["L"].at(t)[0])
        TR = S["R"].fk(plans["R"].at(t)[0])
        assert np.allclose(np.linalg.inv(TL) @ TR, rel0, atol=2e-3)
