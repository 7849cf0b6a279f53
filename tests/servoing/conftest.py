import numpy as np
import pytest

from robots.sim.assets import get_shape
from robots.sim.experts import ScriptedExpert, tcp_yaw
from robots.sim.scenes import make_env
from skills.servoing.alignment import DemoView


@pytest.fixture
def keyframe_scene():
    """A shape-sort scene with a keyframe recorded above the target shape: (env, view, T_keyframe)."""
    env = make_env("shape_sort", "iiwa")
    env.reset(seed=0)
    T_obj = env.object_pose()
    camera_z = get_shape(env.truth.target).height + 0.22
    T_kf = ScriptedExpert(env)._camera_over(T_obj[:2, 3], camera_z + env.spec_robot.camera.T_tcp_cam[2, 3],
                                            tcp_yaw(env.robot.tcp_pose()))
    env.robot.move_to(T_kf)
    T_kf = env.robot.tcp_pose()
    f = env.robot.render()
    view = DemoView(f.rgb, f.depth, env.foreground_mask(f.segmentation, "target_shape"), env.robot.camera.K.copy(),
                    T_kf, env.spec_robot.camera.T_tcp_cam.copy())
    yield env, view, T_kf
    env.close()


def offset_pose(T: np.ndarray, dxyz, dyaw_deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    out = T.copy()
    out[:3, 3] += dxyz
    out[:3, :3] = Rotation.from_euler("z", np.deg2rad(dyaw_deg)).as_matrix() @ T[:3, :3]
    return out
