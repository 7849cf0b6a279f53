"""Pinocchio kinematics vs PyBullet on the composed URDF: FK agreement, IK reach, Jacobian vs finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from robots.config import load_robot_spec
from robots.kinematics import Kinematics
from robots.sim.arm import SimRobot
from robots.sim.world import SimWorld
from robots.urdf import CAMERA_LINK, TCP_LINK

ROBOTS = ("iiwa", "ur3")
POS_TOL = 1e-6
ROT_TOL = 1e-5


def _rot_angle(R: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(R).as_rotvec()))


def _pose_errors(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), _rot_angle(A[:3, :3].T @ B[:3, :3])


def _random_q(spec, rng: np.random.Generator, n: int) -> np.ndarray:
    # The UR3's +-2 pi limits are sampled in full: FK must agree everywhere, not only near home.
    return rng.uniform(spec.lower, spec.upper, size=(n, spec.dof))


@pytest.fixture(scope="module", params=ROBOTS)
def sim_robot(request):
    world = SimWorld()
    try:
        yield SimRobot(world, request.param)
    finally:
        world.close()


@pytest.fixture(scope="module", params=ROBOTS)
def kin(request) -> Kinematics:
    return Kinematics(load_robot_spec(request.param))


# ------------------------------------------------------------------------------------------------ FK vs PyBullet


def test_fk_matches_pybullet_link_poses(sim_robot):
    robot = sim_robot
    spec = robot.spec
    kin = Kinematics(spec)
    frames = {TCP_LINK: robot.tcp_link, CAMERA_LINK: robot.camera_link,
              spec.flange_link: robot.link_index[spec.flange_link]}
    # The flange frame must exist under the same name in Pinocchio (getFrameId returns nframes when missing).
    for name in frames:
        assert kin.model.existFrame(name), name
    rng = np.random.default_rng(1234)
    worst = {name: [0.0, 0.0] for name in frames}
    for q in _random_q(spec, rng, 100):
        for j, qi in zip(robot.arm_joints, q):
            p.resetJointState(robot.body, j, qi, 0.0, physicsClientId=robot.client)
        np.testing.assert_allclose(robot.joint_state()[0], q, atol=1e-12)
        for name, link in frames.items():
            dp, dr = _pose_errors(kin.frame_pose(q, name), robot.link_pose(link))
            worst[name][0] = max(worst[name][0], dp)
            worst[name][1] = max(worst[name][1], dr)
    for name, (dp, dr) in worst.items():
        assert dp <= POS_TOL, f"{spec.name} {name}: FK position differs from PyBullet by {dp:.3e} m"
        assert dr <= ROT_TOL, f"{spec.name} {name}: FK rotation differs from PyBullet by {dr:.3e} rad"


def test_fk_tcp_and_camera_offsets_match_data_file(kin):
    spec = kin.spec
    q = spec.home
    T_flange = kin.frame_pose(q, spec.flange_link)
    T_link_flange = np.eye(4)
    T_link_flange[:3, 3] = spec.flange_offset
    np.testing.assert_allclose(kin.fk(q), T_flange @ T_link_flange @ spec.T_flange_tcp, atol=1e-9)
    np.testing.assert_allclose(np.linalg.inv(kin.fk(q)) @ kin.frame_pose(q, CAMERA_LINK), spec.camera.T_tcp_cam,
                               atol=1e-9)


def test_home_pose_points_tool_down(kin):
    """The data files say: home TCP points down (tool z along -world z), tool x along -world x."""
    T = kin.fk(kin.spec.home)
    assert T[:3, 2] @ np.array([0, 0, -1.0]) > 1 - 1e-3
    assert T[:3, 0] @ np.array([-1.0, 0, 0]) > 1 - 1e-3


# ------------------------------------------------------------------------------------------------ IK


def _starts(spec) -> list[np.ndarray]:
    home = spec.home
    # Two further well-conditioned starts: home with a turned base and a bent wrist.
    a = home.copy()
    a[0] += 0.35
    a[-1] += 0.6
    b = home.copy()
    b[0] -= 0.3
    b[1] += 0.15
    b[-2] += 0.2
    for s in (a, b):
        assert np.all(s > spec.lower) and np.all(s < spec.upper)
    return [home, a, b]


def _perturbed(T: np.ndarray, rng: np.random.Generator, max_offset=0.10, max_angle=np.deg2rad(10.0)) -> np.ndarray:
    """A pose within max_offset / max_angle of T (Cartesian sampling; not necessarily reachable)."""
    d = rng.normal(size=3)
    d *= rng.uniform(0, max_offset) / np.linalg.norm(d)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = Rotation.from_rotvec(axis * rng.uniform(0, max_angle)).as_matrix()
    G = T.copy()
    G[:3, 3] += d
    G[:3, :3] = R @ T[:3, :3]
    return G


def _reachable_target(kin: Kinematics, q0: np.ndarray, rng: np.random.Generator, max_offset=0.10,
                      max_angle=np.deg2rad(10.0)) -> np.ndarray:
    """A random TCP pose within max_offset / max_angle of fk(q0) that is reachable by construction.

    Near the edge of the workspace (the small UR3's home is 7 cm from full stretch) a Cartesian ball of 10 cm
    leaves the reachable set, so the target is the FK of a witness configuration near q0 instead: a random
    joint direction, scaled (to first order, then checked exactly) so that the TCP moves by a random fraction
    of the allowed offset and rotation.
    """
    spec = kin.spec
    T0 = kin.fk(q0)
    J = kin.jacobian(q0, TCP_LINK, pin.LOCAL)
    while True:
        d = rng.normal(size=spec.dof)
        twist = J @ d
        scale = max(np.linalg.norm(twist[:3]) / max_offset, np.linalg.norm(twist[3:]) / max_angle)
        q_w = q0 + d * rng.uniform(0.05, 1.0) / scale
        if np.any(q_w <= spec.lower) or np.any(q_w >= spec.upper):
            continue
        T = kin.fk(q_w)
        dp, dr = _pose_errors(T0, T)
        if dp <= max_offset and dr <= max_angle:
            return T


def test_ik_reaches_random_reachable_targets(kin):
    spec = kin.spec
    rng = np.random.default_rng(7)
    starts = _starts(spec)
    n_total, failures = 200, []
    worst_p = worst_r = 0.0
    for i in range(n_total):
        q0 = starts[i % len(starts)]
        T_goal = _reachable_target(kin, q0, rng)
        res = kin.ik(T_goal, q0)
        assert res.q.shape == (spec.dof,)
        assert np.all(res.q >= spec.lower) and np.all(res.q <= spec.upper), "IK result outside the joint limits"
        dp, dr = _pose_errors(kin.fk(res.q), T_goal)
        worst_p, worst_r = max(worst_p, dp), max(worst_r, dr)
        if not (res.success and dp <= 1e-4 and dr <= 1e-3):
            failures.append((i, res.success, dp, dr, res.iterations))
    assert not failures, f"{spec.name}: {len(failures)}/{n_total} IK targets missed, e.g. {failures[:5]}"
    assert worst_p <= 1e-4 and worst_r <= 1e-3


def test_ik_iiwa_cartesian_ball_targets():
    """The iiwa's home has ample reach: every pose in a 10 cm / 10 deg Cartesian ball around it is solved."""
    kin = Kinematics(load_robot_spec("iiwa"))
    rng = np.random.default_rng(5)
    for q0 in _starts(kin.spec):
        for _ in range(30):
            T_goal = _perturbed(kin.fk(q0), rng)
            res = kin.ik(T_goal, q0)
            dp, dr = _pose_errors(kin.fk(res.q), T_goal)
            assert res.success and dp <= 1e-4 and dr <= 1e-3, (dp, dr, res.iterations)
            assert np.all(res.q >= kin.spec.lower) and np.all(res.q <= kin.spec.upper)


def test_ik_with_posture_keeps_the_tcp_exact():
    """The iiwa's null-space posture pull must not pull the TCP off the goal."""
    kin = Kinematics(load_robot_spec("iiwa"))
    rng = np.random.default_rng(3)
    q0 = kin.spec.home
    for _ in range(20):
        T_goal = _perturbed(kin.fk(q0), rng)
        res = kin.ik(T_goal, q0, q_posture=kin.spec.home, posture_gain=0.05)
        assert res.success
        dp, dr = _pose_errors(kin.fk(res.q), T_goal)
        assert dp <= 1e-4 and dr <= 1e-3


def test_ik_restarts_from_home_when_the_wrist_runs_into_its_limit():
    """A case met in pick and place: the iiwa lifted a shape with its last joint at 100 deg and is to carry it
    over the surface with the tool turned about 150 deg. From there the local solver drives that joint into its
    limit and stalls; from home it reaches the goal. A goal the current joints reach is solved from them."""
    kin = Kinematics(load_robot_spec("iiwa"))
    q_now = np.array([0.41, 0.65, -0.49, -1.92, 0.47, 0.69, 1.75])
    T_goal = np.eye(4)                      # tool pointing down, turned to -91.9 deg about the vertical
    T_goal[:3, :3] = Rotation.from_euler("z", -91.9, degrees=True).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    T_goal[:3, 3] = [0.53, 0.205, 0.168]
    stalled = kin.ik(T_goal, q_now)
    assert not stalled.success and stalled.q[6] == pytest.approx(kin.upper[6])
    res = kin.ik_here_or_from_home(T_goal, q_now, kin.spec.home)
    assert res.success
    dp, dr = _pose_errors(kin.fk(res.q), T_goal)
    assert dp <= 1e-4 and dr <= 1e-3
    near = kin.fk(q_now)
    near[:3, 3] += [0.02, 0.0, -0.02]
    assert np.allclose(kin.ik_here_or_from_home(near, q_now, kin.spec.home).q, kin.ik(near, q_now).q)


def test_ik_far_outside_reach_fails_cleanly(kin):
    q0 = kin.spec.home
    T_goal = kin.fk(q0)
    T_goal[:3, 3] += np.array([3.0, 0.0, 0.0])
    res = kin.ik(T_goal, q0)
    assert res.success is False
    assert res.position_error > 1.0
    assert np.all(np.isfinite(res.q))
    assert np.all(res.q >= kin.spec.lower) and np.all(res.q <= kin.spec.upper)


def test_ik_start_outside_limits_is_clamped(kin):
    spec = kin.spec
    q0 = spec.home.copy()
    q0[1] = spec.upper[1] + 1.0
    res = kin.ik(kin.fk(spec.home), q0)
    assert np.all(res.q >= spec.lower) and np.all(res.q <= spec.upper)


# ------------------------------------------------------------------------------------------------ Jacobian


@pytest.mark.parametrize("frame", [TCP_LINK, CAMERA_LINK])
def test_local_jacobian_matches_finite_differences(kin, frame):
    spec = kin.spec
    rng = np.random.default_rng(11)
    h = 1e-6
    for q in [spec.home] + list(rng.uniform(spec.lower * 0.8, spec.upper * 0.8, size=(5, spec.dof))):
        J = kin.jacobian(q, frame, pin.LOCAL)
        assert J.shape == (6, spec.dof)
        T0 = pin.SE3(kin.frame_pose(q, frame))
        J_fd = np.zeros_like(J)
        for i in range(spec.dof):
            e = np.zeros(spec.dof)
            e[i] = h
            plus = pin.log6(T0.actInv(pin.SE3(kin.frame_pose(q + e, frame)))).vector
            minus = pin.log6(T0.actInv(pin.SE3(kin.frame_pose(q - e, frame)))).vector
            J_fd[:, i] = (plus - minus) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-5, rtol=0)


def test_jacobian_default_frame_is_tcp(kin):
    q = kin.spec.home
    np.testing.assert_array_equal(kin.jacobian(q), kin.jacobian(q, TCP_LINK, pin.LOCAL))


def test_unknown_frame_is_a_named_user_error():
    from robots.config import load_robot_spec
    from robots.errors import CompservoError
    from robots.kinematics import Kinematics

    spec = load_robot_spec("iiwa")
    with pytest.raises(CompservoError, match="no frame 'wrist_cam'"):
        Kinematics(spec).frame_pose(spec.home, "wrist_cam")
