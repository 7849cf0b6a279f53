"""Ruckig joint moves (limits, continuity, rest at the target) and straight Cartesian lines tracked in PyBullet."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.config import load_robot_spec
from robots.errors import CompservoError
from robots.sim.arm import SimRobot
from robots.sim.world import PHYSICS_HZ, SimWorld
from robots.smoothing import JointState, Limits, plan_cartesian_line, plan_joint_move

ROBOTS = ("iiwa", "ur3")
DT = 1.0 / PHYSICS_HZ
REL = 1e-6


def _limits(spec) -> Limits:
    return Limits(spec.max_velocity, spec.max_acceleration, spec.max_jerk)


def _random_target(spec, rng, around: np.ndarray, spread: float = 1.2) -> np.ndarray:
    return np.clip(around + rng.uniform(-spread, spread, spec.dof), spec.lower, spec.upper)


def _random_moving_state(spec, rng) -> JointState:
    """Nonzero velocity and acceleration within the limits, from which the velocity limit can be kept.

    With jerk j, an acceleration a in the direction of motion raises the speed by a^2 / (2 j) before it can be
    brought to zero, so |v| + a^2 / (2 j) <= v_max (otherwise no trajectory can respect v_max).
    """
    v_max, a_max, j_max = spec.max_velocity, spec.max_acceleration, spec.max_jerk
    a = rng.uniform(-0.8, 0.8, spec.dof) * a_max
    head = v_max - a**2 / (2 * j_max)
    v = rng.uniform(-0.8, 0.8, spec.dof) * head
    q = np.clip(spec.home + rng.uniform(-0.5, 0.5, spec.dof), spec.lower + 0.2, spec.upper - 0.2)
    return JointState(q, v, a)


def _check_samples(samples, start: JointState, target: np.ndarray, lim: Limits) -> None:
    t, q, dq, ddq = samples.t, samples.q, samples.dq, samples.ddq
    n = len(t)
    assert q.shape == dq.shape == ddq.shape == (n, len(target))
    assert np.all(np.diff(t) > 0) and t[0] == pytest.approx(DT)
    assert np.all(np.diff(t) <= DT + 1e-12)
    # Limits on the sampled states.
    assert np.all(np.abs(dq) <= lim.velocity * (1 + REL)), np.max(np.abs(dq) / lim.velocity)
    assert np.all(np.abs(ddq) <= lim.acceleration * (1 + REL)), np.max(np.abs(ddq) / lim.acceleration)
    # Finite-difference jerk (Ruckig's jerk is piecewise constant, so the mean over a tick cannot exceed it).
    tt = np.concatenate([[0.0], t])
    acc = np.vstack([start.ddq, ddq])
    jerk = np.diff(acc, axis=0) / np.diff(tt)[:, None]
    assert np.all(np.abs(jerk) <= lim.jerk * (1 + 1e-3) + 1e-6), np.max(np.abs(jerk) / lim.jerk)
    # Continuity with the start state: the first sample is one tick of jerk-limited motion away.
    q0, v0, a0 = start.q, start.dq, start.ddq
    taylor = q0 + v0 * DT + a0 * DT**2 / 2
    np.testing.assert_allclose(q[0], taylor, atol=float(np.max(lim.jerk)) * DT**3 / 6 + 1e-12)
    np.testing.assert_allclose(dq[0], v0 + a0 * DT, atol=float(np.max(lim.jerk)) * DT**2 / 2 + 1e-12)
    assert np.all(np.abs(ddq[0] - a0) <= lim.jerk * DT * (1 + 1e-6))
    # Position and velocity consistent along the whole trajectory (no jumps between samples).
    qq = np.vstack([q0, q])
    vv = np.vstack([v0, dq])
    step = np.diff(qq, axis=0)
    mean_v = 0.5 * (vv[1:] + vv[:-1]) * np.diff(tt)[:, None]
    np.testing.assert_allclose(step, mean_v, atol=float(np.max(lim.acceleration)) * DT**2)
    # Ends at the target, at rest.
    np.testing.assert_allclose(q[-1], target, atol=1e-9)
    np.testing.assert_allclose(dq[-1], 0.0, atol=1e-9)
    np.testing.assert_allclose(ddq[-1], 0.0, atol=1e-9)
    assert samples.duration == pytest.approx(t[-1])


@pytest.mark.parametrize("robot", ROBOTS)
def test_joint_move_from_rest(robot):
    spec = load_robot_spec(robot)
    lim = _limits(spec)
    rng = np.random.default_rng(21)
    for _ in range(10):
        start = JointState.at_rest(_random_target(spec, rng, spec.home, 0.5))
        target = _random_target(spec, rng, spec.home)
        samples = plan_joint_move(start, target, lim, DT)
        _check_samples(samples, start, target, lim)
        # Time-optimal: some joint actually uses a large part of a limit (not a uselessly slow profile).
        assert np.max(np.abs(samples.dq) / lim.velocity) > 0.3 or np.max(np.abs(samples.ddq) / lim.acceleration) > 0.9


@pytest.mark.parametrize("robot", ROBOTS)
def test_joint_move_from_moving_state(robot):
    spec = load_robot_spec(robot)
    lim = _limits(spec)
    rng = np.random.default_rng(22)
    for _ in range(10):
        start = _random_moving_state(spec, rng)
        target = _random_target(spec, rng, start.q)
        _check_samples(plan_joint_move(start, target, lim, DT), start, target, lim)


def test_joint_move_retarget_mid_motion_is_smooth():
    """A new target from a sample of a running move continues without a jump in position, velocity, acceleration."""
    spec = load_robot_spec("iiwa")
    lim = _limits(spec)
    first = plan_joint_move(JointState.at_rest(spec.home), spec.home + 0.8, lim, DT)
    k = len(first.t) // 3
    mid = JointState(first.q[k], first.dq[k], first.ddq[k])
    assert np.linalg.norm(mid.dq) > 0.1
    target = spec.home - 0.4
    _check_samples(plan_joint_move(mid, target, lim, DT), mid, target, lim)


def test_joint_move_to_current_position_is_short():
    spec = load_robot_spec("ur3")
    samples = plan_joint_move(JointState.at_rest(spec.home), spec.home, _limits(spec), DT)
    assert len(samples.t) == 1
    np.testing.assert_allclose(samples.q[-1], spec.home, atol=1e-12)


def test_cartesian_line_requires_rest():
    spec = load_robot_spec("iiwa")
    start = JointState(spec.home.copy(), np.full(spec.dof, 0.1), np.zeros(spec.dof))
    with pytest.raises(CompservoError):
        plan_cartesian_line(start, np.eye(4), np.eye(4), None, _limits(spec), DT)


# ------------------------------------------------------------------------------------------------ on the sim


@pytest.fixture(scope="module", params=ROBOTS)
def sim(request):
    world = SimWorld()
    try:
        robot = SimRobot(world, request.param)
        yield world, robot
    finally:
        world.close()


class _Recorder:
    def __init__(self, robot: SimRobot):
        self.robot = robot
        self.tcp: list[np.ndarray] = []
        self.dq: list[np.ndarray] = []

    def __call__(self, tick: int) -> None:
        self.tcp.append(self.robot.tcp_pose())
        self.dq.append(self.robot.joint_state()[1])


def _record(world: SimWorld, robot: SimRobot, fn):
    rec = _Recorder(robot)
    world.add_tick_listener(rec)
    try:
        result = fn()
    finally:
        world.remove_tick_listener(rec)
    return result, rec


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


def _rot_err(A, B) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).as_rotvec()))


# Directions (and lengths) of straight moves from home that stay inside each arm's workspace; the UR3 is small
# and its home is near the top of its reach, so it does not go up.
LINES = {
    "iiwa": [((1, 0, 0), 0.15), ((-1, 0, 0), 0.12), ((0, 1, 0), 0.15), ((0, -1, 0), 0.10), ((0, 0, 1), 0.12),
             ((0, 0, -1), 0.15), ((1, 1, -1), 0.12)],
    "ur3": [((1, 0, 0), 0.10), ((-1, 0, 0), 0.15), ((0, 1, 0), 0.15), ((0, -1, 0), 0.12), ((0, 0, -1), 0.15),
            ((1, 1, -1), 0.12)],
}


def test_move_linear_follows_the_straight_segment(sim):
    world, robot = sim
    spec = robot.spec
    for direction, length in LINES[spec.name]:
        robot.reset(spec.home)
        T0 = robot.tcp_pose()
        d = np.asarray(direction, float)
        G = T0.copy()
        G[:3, 3] += length * d / np.linalg.norm(d)
        ok, rec = _record(world, robot, lambda: robot.move_linear(G))
        assert ok, f"{spec.name}: straight move along {direction} refused"
        assert len(rec.tcp) > 20
        P = np.array([T[:3, 3] for T in rec.tcp])
        dev = _segment_distance(P, T0[:3, 3], G[:3, 3])
        assert dev.max() <= 2e-3, f"{spec.name} {direction}: TCP leaves the segment by {dev.max() * 1e3:.2f} mm"
        final = np.linalg.norm(robot.tcp_pose()[:3, 3] - G[:3, 3])
        assert final <= 1e-3, f"{spec.name} {direction}: final error {final * 1e3:.2f} mm"
        # Pure translation: the tool keeps its orientation all along.
        assert max(_rot_err(T0, T) for T in rec.tcp) <= 1e-2
        # Progress along the segment is monotone up to tracking noise (no back-and-forth).
        along = (P - T0[:3, 3]) @ (G[:3, 3] - T0[:3, 3]) / length
        assert np.all(np.diff(along) >= -1e-4)
        dq = np.abs(np.array(rec.dq))
        assert np.all(dq <= spec.max_velocity * 1.05), np.max(dq / spec.max_velocity)


def test_move_linear_with_a_turn(sim):
    world, robot = sim
    spec = robot.spec
    robot.reset(spec.home)
    T0 = robot.tcp_pose()
    G = T0.copy()
    G[:3, 3] += [0.0, 0.08, -0.06]
    G[:3, :3] = Rotation.from_euler("z", 0.5).as_matrix() @ T0[:3, :3]
    ok, rec = _record(world, robot, lambda: robot.move_linear(G))
    assert ok
    P = np.array([T[:3, 3] for T in rec.tcp])
    assert _segment_distance(P, T0[:3, 3], G[:3, 3]).max() <= 2e-3
    T_end = robot.tcp_pose()
    assert np.linalg.norm(T_end[:3, 3] - G[:3, 3]) <= 1e-3
    assert _rot_err(T_end, G) <= 1e-3
    assert np.all(np.abs(np.array(rec.dq)) <= spec.max_velocity * 1.05)


@pytest.mark.parametrize("offset", [(1.0, 0.0, 0.0), (0.0, 0.0, 0.6)])
def test_unreachable_line_returns_false_without_moving(sim, offset):
    """Far away, or leaving the workspace part way (the UR3 cannot go 60 cm up; neither can the iiwa 1 m out)."""
    world, robot = sim
    spec = robot.spec
    robot.reset(spec.home)
    q_before = robot.joint_state()[0]
    ticks = world.ticks
    G = robot.tcp_pose()
    G[:3, 3] += offset
    assert robot.move_linear(G) is False
    assert world.ticks == ticks, "the robot was stepped although the line was refused"
    np.testing.assert_array_equal(robot.joint_state()[0], q_before)
    np.testing.assert_array_equal(robot.command.q, q_before)


def test_move_to_reaches_the_goal(sim):
    world, robot = sim
    spec = robot.spec
    robot.reset(spec.home)
    rng = np.random.default_rng(31)
    T_home = robot.tcp_pose()
    for _ in range(3):
        G = T_home.copy()
        G[:3, 3] += rng.uniform(-0.08, 0.08, 3) * [1, 1, 0.5]
        G[:3, :3] = Rotation.from_euler("z", rng.uniform(-0.6, 0.6)).as_matrix() @ T_home[:3, :3]
        ok, rec = _record(world, robot, lambda: robot.move_to(G))
        assert ok
        T_end = robot.tcp_pose()
        assert np.linalg.norm(T_end[:3, 3] - G[:3, 3]) <= 1e-3
        assert _rot_err(T_end, G) <= 1e-2
        assert np.all(np.abs(np.array(rec.dq)) <= spec.max_velocity * 1.05)
        q = robot.joint_state()[0]
        assert np.all(q >= spec.lower - 1e-3) and np.all(q <= spec.upper + 1e-3)


def test_move_to_unreachable_returns_false_without_moving(sim):
    world, robot = sim
    robot.reset(robot.spec.home)
    q_before = robot.joint_state()[0]
    ticks = world.ticks
    G = robot.tcp_pose()
    G[:3, 3] += [3.0, 0.0, 0.0]
    assert robot.move_to(G) is False
    assert world.ticks == ticks
    np.testing.assert_array_equal(robot.joint_state()[0], q_before)
