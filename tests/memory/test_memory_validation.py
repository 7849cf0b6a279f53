"""Every damaged or inconsistent demo file must give a BankError naming the file and the field."""

from pathlib import Path

import h5py
import numpy as np
import pytest

from skills.memory import BankError, read_demo, validate_demo_file, write_demo


@pytest.fixture(scope="module")
def good_file(tmp_path_factory, make_demo) -> bytes:
    p = tmp_path_factory.mktemp("good") / "demo_0003.h5"
    write_demo(p, make_demo())
    return p.read_bytes()


@pytest.fixture
def path(tmp_path, good_file) -> Path:
    # Each test damages its own copy of one valid file.
    p = tmp_path / "demo_0003.h5"
    p.write_bytes(good_file)
    return p


def _edit(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)


def _fails(path, *fragments):
    with pytest.raises(BankError) as info:
        read_demo(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_valid_file_passes(path):
    assert validate_demo_file(path).num_frames == 40


def test_truncated_file(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _fails(path, "not a readable HDF5 file (truncated or corrupt?)")


def test_flipped_byte_in_image_data_is_detected(path):
    with h5py.File(path, "r") as f:
        offset = f["keyframes/3/rgb"].id.get_chunk_info(0).byte_offset
    data = bytearray(path.read_bytes())
    data[offset + 1000] ^= 0xFF
    path.write_bytes(bytes(data))
    _fails(path, "not a readable HDF5 file", "keyframes/3/rgb")


def test_not_hdf5_at_all(path):
    path.write_bytes(b"\x89PNG not a demo" * 100)
    _fails(path, "not a readable HDF5 file")


def test_missing_file(tmp_path):
    with pytest.raises(BankError, match="no such demo file"):
        read_demo(tmp_path / "demo_0009.h5")


def test_wrong_schema_version(path):
    _edit(path, lambda f: f.attrs.__setitem__("schema_version", 2))
    _fails(path, "schema_version", "is 2", "version 1")


def test_empty_mask(path):
    _edit(path, lambda f: f["keyframes/2/mask"].__setitem__(Ellipsis, 0))
    assert _fails(path) == f"{path}: field keyframes/2/mask is empty (all False) on a servo keyframe"


def test_nan_in_poses(path):
    def poison(f):
        f["tcp_poses"][5, 0, 3] = np.nan
    _edit(path, poison)
    _fails(path, "field tcp_poses", "non-finite")


def test_nan_in_rel_motion(path):
    def poison(f):
        f["keyframes/4/rel_motion"][0, 0] = np.nan
    _edit(path, poison)
    _fails(path, "field keyframes/4/rel_motion", "non-finite")


def test_rotation_not_orthonormal(path):
    def skew(f):
        f["action_tcp_goal"][7, 0, 0] += 1e-4
    _edit(path, skew)
    _fails(path, "field action_tcp_goal", "orthonormal", "(7,)")


def test_keyframe_frame_out_of_range(path):
    _edit(path, lambda f: f["keyframes/5"].attrs.__setitem__("frame", 40))
    _fails(path, "field keyframes/5/frame", "out of range")


def test_missing_field(path):
    _edit(path, lambda f: f.__delitem__("gripper_opening"))
    _fails(path, "field gripper_opening is missing")


def test_missing_keyframe_attribute(path):
    _edit(path, lambda f: f["keyframes/1"].attrs.__delitem__("kind"))
    _fails(path, "field keyframes/1/kind is missing")


def test_unknown_kind_and_gripper_action(path):
    _edit(path, lambda f: f["keyframes/1"].attrs.__setitem__("kind", "teleport"))
    _fails(path, "field keyframes/1/kind", "teleport")
    _edit(path, lambda f: f["keyframes/1"].attrs.__setitem__("kind", "servo"))
    _edit(path, lambda f: f["keyframes/1"].attrs.__setitem__("gripper_action", "wave"))
    _fails(path, "field keyframes/1/gripper_action", "wave")


def test_wrong_dtype(path):
    def retype(f):
        data = f["tcp_poses"][()]
        del f["tcp_poses"]
        f["tcp_poses"] = data.astype(np.float32)
    _edit(path, retype)
    _fails(path, "field tcp_poses", "float32")


def test_inconsistent_frame_count(path):
    def shorten(f):
        data = f["action_gripper"][()]
        del f["action_gripper"]
        f["action_gripper"] = data[:-1]
    _edit(path, shorten)
    _fails(path, "field action_gripper", "(39,)")


def test_image_size_mismatch(path):
    def shrink(f):
        rgb = f["keyframes/3/rgb"][()]
        del f["keyframes/3/rgb"]
        f["keyframes/3/rgb"] = rgb[:128]
    _edit(path, shrink)
    _fails(path, "field keyframes/3/rgb has shape (128, 256, 3)")


def test_depth_stored_as_float_is_rejected(path):
    def retype(f):
        del f["keyframes/0/depth"]
        f["keyframes/0/depth"] = np.full((256, 256), np.nan, np.float32)
    _edit(path, retype)
    _fails(path, "field keyframes/0/depth", "uint16")
