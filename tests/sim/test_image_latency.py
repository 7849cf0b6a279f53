"""The colour stream's latency in the simulator (robots/sim/image_latency.py, SimRobot.render/observe): a frame shows
the world as it was `latency` ago, the observation's pose is the one measured now, and rendering the past leaves the
physics as it was."""
from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p
import pytest

from robots.sim.profiles import ColourProfile, load_profile
from robots.sim.realism import Realism
from robots.sim.tasks import make_env

LATENCY_S = 0.1
LATE = dataclasses.replace(load_profile("ideal"), colour=ColourProfile(latency_s=(LATENCY_S, LATENCY_S)))


def _env(profile=LATE, seed=1):
    env = make_env("shape_sort", "ur3", realism=profile)
    env.reset(seed=seed)
    return env


def _joint_log(env) -> list[np.ndarray]:
    """The arm's joints after every physics tick, recorded by the test itself."""
    log = []
    env.world.add_tick_listener(lambda tick: log.append(env.robot.joint_state()[0]))
    return log


def _centroid(segmentation: np.ndarray, body: int) -> np.ndarray:
    return np.argwhere(segmentation == body).mean(axis=0)


def test_latency_is_drawn_per_episode_within_the_profiles_range():
    prof = load_profile("realistic")
    lo, hi = prof.colour.latency_s
    assert (lo, hi) == (0.06, 0.14)
    draws = [Realism(prof, "ur3", seed, np.eye(4), np.eye(3)).image_latency for seed in range(20)]
    assert all(lo <= d <= hi for d in draws) and len(set(draws)) == 20
    assert Realism(prof, "ur3", 3, np.eye(4), np.eye(3)).image_latency == draws[3]       # the same seed, the same
    assert Realism("ideal", "ur3", 3, np.eye(4), np.eye(3)).image_latency == 0.0
    # The draw has a stream of its own: every other draw of the episode is what it was without a latency.
    no_latency = dataclasses.replace(prof, colour=dataclasses.replace(prof.colour, latency_s=(0.0, 0.0)))
    a, b = Realism(prof, "ur3", 3, np.eye(4), np.eye(3)), Realism(no_latency, "ur3", 3, np.eye(4), np.eye(3))
    assert a.light == b.light and a.table_texture == b.table_texture and a.distractor_count == b.distractor_count
    assert a.truth()["image_latency_s"] == round(draws[3], 4)


@pytest.mark.slow
def test_a_moving_arm_is_seen_where_it_was_latency_ago_and_measured_where_it_is():
    env = _env()
    twin = _env(profile="ideal")        # the same scene without latency, for the reference views
    try:
        robot, log = env.robot, _joint_log(env)
        ticks_before = env.world.ticks
        goal = robot.tcp_pose()
        goal[0, 3] += 0.06
        assert robot.start_move(goal)
        robot.advance(0.4)                                  # mid-motion
        assert robot.arm_moving
        lag = int(round(LATENCY_S / env.world.dt))
        q_then, q_now = log[-1 - lag], log[-1]
        T_cam_then = robot.kin.fk(q_then) @ robot.realism.T_tcp_cam
        T_cam_now = robot.kin.fk(q_now) @ robot.realism.T_tcp_cam
        speed = np.linalg.norm(T_cam_now[:3, 3] - T_cam_then[:3, 3]) / LATENCY_S
        assert speed > 0.05                                 # m/s: the camera moved 5 mm or more within the window

        obs = robot.observe()
        # The frame is paired with the joints of its capture time, not those measured now.
        np.testing.assert_allclose(obs.joint_positions, q_then, atol=1e-12)
        np.testing.assert_allclose(obs.T_world_tcp, robot.kin.fk(q_then), atol=1e-12)
        assert obs.captured_at == pytest.approx(robot.now() - LATENCY_S)       # the capture time says so too
        assert np.linalg.norm(obs.T_world_tcp[:3, 3] - robot.kin.fk(q_now)[:3, 3]) > 0.004
        seen = robot.render()                                                  # the segmentation of the same frame

        # The reference: the twin scene, as many ticks later, its arm put where this one was `latency` ago.
        twin.world.step(env.world.ticks - ticks_before)
        twin.robot.reset(q_then)
        then = twin.robot.render(age_s=0.0)
        twin.robot.reset(q_now)
        now = twin.robot.render(age_s=0.0)
        target = env.truth.object_ids[env.truth.target]
        same = np.all(obs.rgb == then.frame.rgb, axis=-1)
        assert same.mean() > 0.999 and np.abs(obs.rgb.astype(float) - then.frame.rgb).mean() < 0.05
        assert np.abs(obs.rgb.astype(float) - now.frame.rgb).mean() > 5.0
        # A fixed point (the target shape's centre) lies where the earlier camera saw it, pixels from where it is now.
        np.testing.assert_allclose(_centroid(seen.segmentation, target), _centroid(then.segmentation, target),
                                   atol=0.05)
        assert np.linalg.norm(_centroid(seen.segmentation, target) - _centroid(now.segmentation, target)) > 10
    finally:
        env.close()
        twin.close()


@pytest.mark.slow
def test_at_rest_the_frame_is_the_one_without_latency():
    env, exact = _env(), _env(profile="ideal")
    try:
        for e in (env, exact):
            goal = e.robot.tcp_pose()
            goal[1, 3] -= 0.04
            assert e.robot.move_to(goal)
            e.robot.advance(LATENCY_S + 0.05)               # at rest for longer than the latency
        a, b = env.robot.observe(), exact.robot.observe()
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.T_world_tcp, b.T_world_tcp)
    finally:
        env.close()
        exact.close()


@pytest.mark.slow
def test_a_shape_pushed_just_now_is_still_seen_where_it_was_and_rendering_leaves_the_physics_alone():
    def pushed(observe: bool):
        env = _env()
        c, target = env.world.client, env.truth.object_ids[env.truth.target]
        before = env.robot.render(age_s=0.0).segmentation
        pos, orn = p.getBasePositionAndOrientation(target, physicsClientId=c)
        p.resetBasePositionAndOrientation(target, [pos[0] + 0.03, pos[1], pos[2]], orn, physicsClientId=c)
        env.robot.advance(0.03)                             # less than the latency
        views = [env.robot.render().segmentation] if observe else []     # captured before the push
        env.robot.advance(LATENCY_S)
        views += [env.robot.render().segmentation] if observe else []    # captured after it
        env.robot.advance(0.5)
        state = (p.getBasePositionAndOrientation(target, physicsClientId=c), env.robot.joint_state())
        env.close()
        return before, views, target, state

    before, (early, late), target, watched = pushed(observe=True)
    _, _, _, unwatched = pushed(observe=False)
    assert np.array_equal(early == target, before == target)
    assert np.linalg.norm(_centroid(late, target) - _centroid(before, target)) > 10
    # Putting the past back for a render and restoring the present changes nothing in the physics, bit for bit.
    assert watched[0] == unwatched[0]
    np.testing.assert_array_equal(watched[1][0], unwatched[1][0])
    np.testing.assert_array_equal(watched[1][1], unwatched[1][1])
