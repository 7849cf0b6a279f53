import numpy as np
import pytest

from skills.memory import Demonstration, FieldError, Keyframe


def test_properties(demo):
    assert demo.image_size == (256, 256)
    assert demo.num_frames == 40
    assert demo.keyframe_names[6] == "over_target"


def test_wrong_dtype_is_a_value_error_naming_the_field(demo):
    with pytest.raises(ValueError, match="tcp_poses.*float32"):
        Demonstration(**{**demo.__dict__, "tcp_poses": demo.tcp_poses.astype(np.float32)})


def test_frame_count_mismatch(demo):
    with pytest.raises(FieldError, match=r"field gripper_opening has shape \(39,\)"):
        Demonstration(**{**demo.__dict__, "gripper_opening": demo.gripper_opening[:-1]})


def test_keyframe_frame_out_of_range(demo):
    kfs = list(demo.keyframes)
    kfs[2] = Keyframe(**{**kfs[2].__dict__, "frame": 40})
    with pytest.raises(FieldError, match=r"keyframes/2/frame is 40; out of range"):
        Demonstration(**{**demo.__dict__, "keyframes": kfs})


def test_keyframe_rejects_unknown_kind_and_mismatched_mask(demo):
    kf = demo.keyframes[0]
    with pytest.raises(FieldError, match="kind"):
        Keyframe(**{**kf.__dict__, "kind": "jump"})
    with pytest.raises(FieldError, match="field mask has dtype uint8"):
        Keyframe(**{**kf.__dict__, "mask": kf.mask.astype(np.uint8)})


def test_per_frame_images_must_match_keyframe_size(demo):
    with pytest.raises(FieldError, match="frames/rgb"):
        Demonstration(**{**demo.__dict__, "frame_rgb": np.zeros((40, 128, 128, 3), np.uint8)})
