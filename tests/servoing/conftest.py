import pytest

from executive.evaluation.servo_check import keyframe_above_target
from robots.sim.tasks import make_env


@pytest.fixture
def keyframe_scene():
    """A shape-sort scene with a keyframe recorded above the target shape: (env, view, T_keyframe)."""
    env = make_env("shape_sort", "iiwa")
    env.reset(seed=0)
    view, T_kf = keyframe_above_target(env)
    yield env, view, T_kf
    env.close()
