"""grasp_sim.grasping.motion, numerically: IK (seeding, tolerances, joint limits, unreachable targets), the
cubic-profile joint trajectories against their velocity and acceleration limits (finite differences), and the
straight-line TCP paths of the descent and the lift.

Tolerances, stated once: the IK's own ``pos_tol`` (1 mm) and ``rot_tol`` (0.5 deg); joint limits to 1e-9 rad;
trajectory limits to a relative 1e-9 (the finite differences of a cubic are exact up to rounding); a straight
line to 1.5 mm (the IK tolerance at the waypoints plus the chord between 1 cm waypoints).
"""

import math

import mink
import numpy as np
import pytest

from grasp_sim import geometry as geo
from grasp_sim.errors import IKFailure
from grasp_sim.grasping.motion import (
    ArmIK,
    cartesian_line,
    cubic_profile,
    joint_trajectory,
    move_duration,
    path_trajectory,
    top_down_R,
)
from grasp_sim.world.robots import get_arm
from grasp_sim.world.scene import ARM_LAYOUTS

RIGS = [("ur5", "robotiq_2f85"), ("ur5", "onrobot_rg2"), ("ur3", "robotiq_2f85"), ("ur3", "onrobot_rg2")]
#: The highest TCP (m above the table) each rig reaches top-down over its whole workspace, a few cm inside
#: the measured envelope: the corners first fail at 0.45 / 0.41 (UR5 + 2F-85 / RG2) and 0.29 / 0.24 m (UR3),
#: where the wrist is out of the arm's reach. A grasp at z plus the 0.15 m lift must stay below it.
Z_MAX = {
    ("ur5", "robotiq_2f85"): 0.40,
    ("ur5", "onrobot_rg2"): 0.36,
    ("ur3", "robotiq_2f85"): 0.25,
    ("ur3", "onrobot_rg2"): 0.21,
}
DT = 0.002  # the scenes' physics step: one setpoint per step

_IK: dict[tuple[str, str], ArmIK] = {}


def _ik(arm: str, gripper: str) -> ArmIK:
    if (arm, gripper) not in _IK:
        _IK[arm, gripper] = ArmIK(arm, gripper)
    return _IK[arm, gripper]


def _yaw_error(R: np.ndarray, yaw: float) -> float:
    """Rotation (rad) from the top-down grasp at ``yaw``; a parallel gripper at yaw + pi is the same grasp."""
    return min(geo.rotation_angle(R.T @ top_down_R(yaw)), geo.rotation_angle(R.T @ top_down_R(yaw + math.pi)))


def _within_limits(ik: ArmIK, q: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.all(q >= ik.lower - tol) and np.all(q <= ik.upper + tol))


# ------------------------------------------------------------------------------------------------------ IK
@pytest.mark.parametrize("arm,gripper", RIGS)
def test_seeded_ik_reaches_random_top_down_targets_over_the_workspace(arm, gripper):
    ik = _ik(arm, gripper)
    ws = ARM_LAYOUTS[arm].workspace
    z_range = (0.0, Z_MAX[arm, gripper])  # from a flat object's grasp (~0) up
    rng = np.random.default_rng(7)
    targets = [(x, y, z) for x in ws.x for y in ws.y for z in z_range]  # the corners of the box
    targets += list(zip(rng.uniform(*ws.x, 60), rng.uniform(*ws.y, 60), rng.uniform(*z_range, 60), strict=True))
    for p in targets:
        yaw = float(rng.uniform(-math.pi, math.pi))
        r = ik.solve(p, yaw)
        assert r.converged, f"{arm}+{gripper}: no IK for {np.round(p, 3)} yaw {yaw:.2f} ({r.position_error:.4f} m)"
        pos, R = ik.fk(r.q)  # checked independently of the solver's own bookkeeping
        assert np.linalg.norm(pos - np.asarray(p)) < ik.pos_tol
        assert _yaw_error(R, yaw) < ik.rot_tol
        assert R[2, 2] < -math.cos(ik.rot_tol)  # the approach axis points down
        assert _within_limits(ik, r.q)


def test_ik_reaches_the_fk_pose_of_random_joint_configurations():
    """Any orientation (not only top-down), from a start 0.15 rad from a configuration that reaches it."""
    ik = _ik("ur5", "robotiq_2f85")
    rng = np.random.default_rng(3)
    home = np.array(get_arm("ur5").home_qpos)
    for _ in range(40):
        q_true = np.clip(home + rng.uniform(-0.8, 0.8, 6), ik.lower, ik.upper)
        p, R = ik.fk(q_true)
        q_init = q_true + rng.uniform(-0.15, 0.15, 6)
        r = ik.solve(p, 0.0, q_init=q_init, R=R)
        assert r.converged, (q_true, r)
        pos, Rm = ik.fk(r.q)
        assert np.linalg.norm(pos - p) < ik.pos_tol
        assert geo.rotation_angle(Rm.T @ R) < ik.rot_tol
        assert _within_limits(ik, r.q)


def test_ik_respects_joint_limits_it_cannot_reach_through():
    """With the base joint limited to +-0.2 rad about its home angle, a target 90 deg around the base is out of
    reach: the IK must fail there rather than leave its limits (and still reach targets inside them)."""
    ik = ArmIK("ur5", "robotiq_2f85")  # its own instance: the limits are edited
    q0 = ik.q_ref[0]
    ik.model.jnt_range[0] = (q0 - 0.2, q0 + 0.2)
    ik.lower[0], ik.upper[0] = q0 - 0.2, q0 + 0.2
    ik.limits = [mink.ConfigurationLimit(ik.model)]
    p_home, _ = ik.fk(ik.q_ref)
    inside = p_home + np.array([0.0, 0.0, -0.1])
    r = ik.solve(inside, ik._yaw_ref)
    assert r.converged and _within_limits(ik, r.q)
    c, s = math.cos(math.pi / 2), math.sin(math.pi / 2)
    outside = np.array([c * p_home[0] - s * p_home[1], s * p_home[0] + c * p_home[1], p_home[2]])
    r = ik.solve(outside, 0.0)
    assert not r.converged
    assert _within_limits(ik, r.q, tol=1e-6)  # mink's limit is a QP constraint on the step: met to ~1e-6 rad
    with pytest.raises(IKFailure):
        ik.solve_or_raise(outside, 0.0)


def test_unreachable_targets_raise_ik_failure():
    ik = _ik("ur5", "robotiq_2f85")
    far = [1.5, 0.0, 0.1]  # beyond the UR5's 0.85 m reach
    r = ik.solve(far, 0.0)
    assert not r.converged and r.position_error > 0.1
    assert _within_limits(ik, r.q, tol=1e-6)
    with pytest.raises(IKFailure, match=r"IK did not reach the grasp at \[1\.5, 0\.0, 0\.1\] m"):
        ik.solve_or_raise(far, 0.0, what="grasp")
    q = ik.solve_or_raise([0.5, 0.0, 0.1], 0.0)
    with pytest.raises(IKFailure, match="straight-line path leaves the reachable space"):
        cartesian_line(ik, q, [0.5, 0.0, 0.1], [1.5, 0.0, 0.1], ik.fk(q)[1], step=0.05)


# ---------------------------------------------------------------------------------------------- trajectories
def _derivatives(q0: np.ndarray, setpoints: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Finite-difference velocity and acceleration of the setpoints, at rest at ``q0`` before and held at the
    last setpoint after (as the executor runs them)."""
    q = np.vstack([q0, q0, setpoints, setpoints[-1:], setpoints[-1:]])
    v = np.diff(q, axis=0) / dt
    return v, np.diff(v, axis=0) / dt


@pytest.mark.parametrize("arm", ["ur5", "ur3"])
@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_joint_trajectory_stays_within_its_velocity_and_acceleration_limits(arm, scale):
    spec = get_arm(arm)
    vmax = np.array(spec.velocity_limits) * scale
    amax = np.array(spec.acceleration_limits) * scale
    rng = np.random.default_rng(11)
    for _ in range(25):
        q0 = rng.uniform(-2.0, 2.0, 6)
        q1 = q0 + rng.uniform(-2.5, 2.5, 6) * (rng.random(6) < 0.8)  # some joints stay
        traj = joint_trajectory(q0, q1, vmax, amax, DT)
        assert traj.shape[1] == 6
        np.testing.assert_array_equal(traj[-1], q1)
        v, a = _derivatives(q0, traj, DT)
        assert np.all(np.abs(v) <= vmax * (1 + 1e-9)), np.max(np.abs(v) / vmax)
        assert np.all(np.abs(a) <= amax * (1 + 1e-9)), np.max(np.abs(a) / amax)
        # The shortest such move: some joint comes close to one of its limits (one physics step of rounding).
        use = max(np.max(np.abs(v) / vmax), np.max(np.abs(a) / amax))
        assert use > 0.95
        assert len(traj) * DT == pytest.approx(move_duration(q1 - q0, vmax, amax), abs=DT)


def test_joint_trajectory_min_time_and_a_move_of_nothing():
    vmax, amax = np.full(6, math.pi), np.full(6, 3.0)
    q0 = np.zeros(6)
    q1 = np.full(6, 0.01)
    traj = joint_trajectory(q0, q1, vmax, amax, DT, min_time=0.5)
    assert len(traj) == math.ceil(0.5 / DT)  # the floor of the duration, not the (shorter) limits
    v, a = _derivatives(q0, traj, DT)
    assert np.all(np.abs(v) <= vmax) and np.all(np.abs(a) <= amax)
    still = joint_trajectory(q1, q1, vmax, amax, DT)
    np.testing.assert_array_equal(still, q1[None, :])
    assert move_duration(np.zeros(6), vmax, amax) == 0.0
    s = cubic_profile(100)
    assert s[-1] == 1.0 and np.all(np.diff(s) > 0)


def test_path_trajectory_keeps_its_limits_and_its_polyline():
    vmax, amax = np.array(get_arm("ur5").velocity_limits), np.array(get_arm("ur5").acceleration_limits)
    rng = np.random.default_rng(5)
    # A straight joint-space line cut into uneven pieces: one smooth move, both limits hold.
    a_, b_ = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    cuts = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 7)]))
    line = a_ + cuts[:, None] * (b_ - a_)
    traj = path_trajectory(line, vmax, amax, DT)
    np.testing.assert_allclose(traj[-1], b_, atol=1e-12)
    v, a = _derivatives(line[0], traj, DT)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-9)) and np.all(np.abs(a) <= amax * (1 + 1e-9))
    # A bent polyline: speeds hold everywhere (accelerations only within each segment: corners are turned
    # instantly by design, the descent's waypoints being nearly collinear).
    bent = np.cumsum(rng.uniform(-0.4, 0.4, (6, 6)), axis=0)
    traj = path_trajectory(bent, vmax, amax, DT)
    v, _ = _derivatives(bent[0], traj, DT)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-9))
    np.testing.assert_allclose(traj[-1], bent[-1], atol=1e-12)
    # Every setpoint lies on the polyline (distance to its nearest segment).
    seg_a, seg_d = bent[:-1], np.diff(bent, axis=0)
    for q in traj[:: max(1, len(traj) // 50)]:
        t = np.clip(np.einsum("ij,ij->i", q - seg_a, seg_d) / np.einsum("ij,ij->i", seg_d, seg_d), 0, 1)
        assert np.min(np.linalg.norm(seg_a + t[:, None] * seg_d - q, axis=1)) < 1e-9
    np.testing.assert_array_equal(path_trajectory(np.ones((3, 6)), vmax, amax, DT), np.ones((1, 6)))


# --------------------------------------------------------------------------------------------- straight lines
@pytest.mark.parametrize("arm,gripper", RIGS)
def test_descent_and_lift_stay_on_the_straight_line(arm, gripper):
    """The executor's moves: from the pre-grasp 0.12 m straight down to the grasp and back up, timed by
    path_trajectory at half speed; every setpoint's TCP stays on the line, upright and in order."""
    ik = _ik(arm, gripper)
    ws = ARM_LAYOUTS[arm].workspace
    rng = np.random.default_rng(2)
    spec = get_arm(arm)
    vmax, amax = 0.5 * np.array(spec.velocity_limits), 0.5 * np.array(spec.acceleration_limits)
    for _ in range(4):
        grasp = np.array([rng.uniform(*ws.x), rng.uniform(*ws.y), rng.uniform(0.0, 0.1)])
        pre = grasp + [0.0, 0.0, 0.12]
        q_pre = ik.solve_or_raise(pre, float(rng.uniform(-math.pi, math.pi)))
        R = ik.fk(q_pre)[1]
        down = cartesian_line(ik, q_pre, pre, grasp, R)
        up = cartesian_line(ik, down[-1], grasp, pre, R)  # the lift starts where the descent ended
        for p0, p1, path in ((pre, grasp, down), (grasp, pre, up)):
            u = (p1 - p0) / np.linalg.norm(p1 - p0)
            assert np.linalg.norm(ik.fk(path[-1])[0] - p1) < ik.pos_tol
            along_prev = -np.inf
            for q in path_trajectory(path, vmax, amax, DT):
                pos, Rm = ik.fk(q)
                w = pos - p0
                along = float(w @ u)
                assert np.linalg.norm(w - along * u) < 1.5e-3  # off the line, m
                assert geo.rotation_angle(Rm.T @ R) < 2 * ik.rot_tol
                assert along > along_prev - 1e-3  # never backs up along the line by more than the IK tolerance
                along_prev = along
                assert _within_limits(ik, q)
