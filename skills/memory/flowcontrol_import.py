"""Read one recording made with the authors' FlowControl tools (Argus et al. 2020) as a bank Demonstration.

Layout read, one folder per recording, and where each fact was confirmed (github.com/lukashermann/robot_io at
14cc2ae, the recorder FlowControl uses; github.com/BlGene/flowcontrol at fe57195, FlowControl itself):

  frame_NNNNNN.npz   one per frame, numbered 0..N-1 (robot_io recorder/simple_recorder.py: SimpleRecorder.step
                     names them frame_{count:06d}.npz and saves the observation's keys plus action, done, rew, info)
    rgb_gripper      (H,W,3) uint8 RGB (robot_io cams/realsense/realsense.py: the rgb8 colour stream)
    depth_gripper    (H,W) uint16 counts, metres = counts / 65535 * 4, clipped to 0..4 m on writing (robot_io
                     utils/utils.py depth_img_to_uint16 / depth_img_from_uint16 with max_depth=4; FlowControl
                     flow_control/demo/simple_loader_robotio.py reads it with the same formula); aligned to the colour
                     stream (realsense.py); 0 = no depth (robot_io cams/camera.py deprojects only depth > 0)
    robot_state      pickled dict: tcp_pos (x,y,z) m, tcp_orn quaternion (x,y,z,w), joint_positions rad,
                     gripper_opening_width m (robot_io robot_interface/base_robot_interface.py get_state; the UR
                     interface, ur_interface.py, records the width as None). A 3-value tcp_orn is read as euler 'xyz',
                     as FlowControl's simple_loader_robotio.py pos_orn_to_matrix does
    action           pickled dict {"motion": (position, orientation, gripper), "ref": "abs" | "rel"}; gripper
                     1 = open, -1 = close (robot_io envs/robot_env.py RobotEnv.step; FlowControl
                     demo_segment/trajectory_utils.py get_keep_from_gripper)
  camera_info.npz    gripper_extrinsic_calibration: 4x4 T_tcp_cam (robot_io calibration/gripper_cam_calibration.py
                     computes T_tcp_cam, cams/camera_manager.py save_calibration stores it under this key);
                     gripper_intrinsics: pickled dict width, height, fx, fy, cx, cy of the sensor image, and
                     crop_coords, resize_resolution, dist_coeffs (realsense.py get_intrinsics; cams/camera.py crops
                     rows r0:r1, columns c0:c1 first, then resizes to (W, H))
  servo_keep.json    {"<frame>": {"name", "skip", "grip_dist", "pre", ...}}: the kept keyframes; skip = true means
                     FlowControl steps past the frame without servoing (demo_segment/Segment_Color.ipynb writes it,
                     demo/playback_env_servo.py reads its keys as ints, servoing/module.py get_threshold_or_skip)
  servo_mask.npz     mask (N,H,W) integer object labels and fg (N,) the foreground label of each frame;
                     foreground = mask[i] == fg[i] (Segment_Color.ipynb; playback_env_servo.py load_masks)

Mapping onto the bank schema, and what had to be decided because the recording does not say:
  - keyframes are the kept frames in frame order; kind "skip" where skip is true, else "servo"; rel_motion is
    inv(T_world_tcp[previous keyframe]) @ T_world_tcp[this keyframe], identity for the first.
  - a keyframe's gripper action is the commanded gripper change between it and the next keyframe (after the last
    one: the end of the recording). FlowControl keeps its gripper_close / gripper_open keyframe on the last frame
    before the command changes, so the change runs once that keyframe is reached, as the executor does.
  - names: the caller's, if given; else the scripted expert's when the recording keeps as many keyframes as the
    expert records and the gripper changes fall on the expert's gripper_close / gripper_open; else keyframe_00,
    keyframe_01, ..., which only the 1-part partition can cut (parts.py cuts at named keyframes). FlowControl's own
    names (demo_start, motion-3, gripper_close, ...) are kept in the provenance.
  - mask_label is "object_<fg>" (the recording names no objects; "none" where fg < 0, FlowControl's "no anchor").
  - depth 0 and 65535 (0 m, or >= 4 m clipped by the recorder, so unknown) become 0 = invalid.
  - K is fx, fy, cx, cy moved by the crop and scaled by the resize; dist_coeffs are ignored, as FlowControl's
    rgbd_camera.py RGBDCamera ignores them.
  - action_tcp_goal is the commanded pose for "abs" actions; for relative or empty commands, which robot_io turns
    into poses with controller state and settings that are not recorded (control/rel_action_control.py), it is the
    pose recorded at the next frame. A frame without a gripper command keeps the previous command.
  - the control rate is not recorded: 30 Hz unless told (robot_io conf/env/env.yaml freq: 30).
  - a frame without a gripper width is an error unless the caller gives the fully open width; the command then
    stands in for the width (open width when open, 0 when closed).
  - seed 0 (no simulated scene), attempts 1.
Anything else that is missing or has another shape is a RecordingError naming the file and field.
"""

from __future__ import annotations

import json
import pickle
import re
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from robots.config import ROBOTS
from robots.errors import CompservoError
from skills.memory.bank import Bank
from skills.memory.checks import check_demo
from skills.memory.demo_file import read_header
from skills.memory.errors import BankError
from skills.memory.parts import PARTITIONS, expert_keyframes, partition_names
from skills.memory.schema import Demonstration, FieldError, Keyframe

FORMAT = "flowcontrol"
DEPTH_MAX_M = 4.0  # robot_io depth_img_to_uint16(max_depth=4)
DEPTH_FULL_SCALE = np.iinfo(np.uint16).max  # counts at DEPTH_MAX_M, and for anything farther
DEFAULT_CONTROL_RATE_HZ = 30.0  # robot_io conf/env/env.yaml
GRIPPER_OPEN, GRIPPER_CLOSE = 1, -1  # robot_io RobotEnv.step

# The scripted expert's keyframes up to the finishing move (robots/sim/experts.py ScriptedExpert.waypoints); the
# finishing move is named after the task's finishing skill, then the gripper opens and the hand retreats.
_GRIPPER_NAMES = {"gripper_close": "close", "gripper_open": "open"}
_FRAME_FILE = re.compile(r"^frame_(\d+)\.npz$")


class RecordingError(CompservoError):
    """A FlowControl recording cannot be read as a demonstration; the message names the file and field."""


def expert_keyframe_names(task: str) -> tuple[str, ...]:
    """The keyframe names the scripted expert records for task (BankError for an unknown task)."""
    return tuple(k[0] for k in expert_keyframes(task))


# ----------------------------------------------------------------------------------------- .npz members

# robot_state, action and gripper_intrinsics are pickled dicts. Unpickling runs whatever a file asks for, and
# recordings come from other people, so only the numpy callables that rebuild arrays and scalars are allowed.
_NUMPY_GLOBALS = frozenset(
    {(module, name) for module in ("numpy.core.multiarray", "numpy._core.multiarray")
     for name in ("_reconstruct", "scalar")}
    | {("numpy", "ndarray"), ("numpy", "dtype")}
)


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> object:
        if (module, name) not in _NUMPY_GLOBALS:
            raise pickle.UnpicklingError(f"holds a {module}.{name} object")
        with warnings.catch_warnings():
            # numpy 2 reads numpy 1 pickles through its numpy.core alias, which warns on import.
            warnings.simplefilter("ignore", DeprecationWarning)
            return super().find_class(module, name)


class _Npz:
    """The members of one .npz file, read one at a time without numpy's unrestricted unpickling."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.zip = zipfile.ZipFile(path)
        except (OSError, zipfile.BadZipFile) as e:
            raise RecordingError(f"{path}: not a readable .npz file ({e})") from e
        self.keys = sorted(n[: -len(".npy")] for n in self.zip.namelist() if n.endswith(".npy"))

    def __enter__(self) -> _Npz:
        return self

    def __exit__(self, *exc: object) -> None:
        self.zip.close()

    def _header(self, fp) -> tuple[tuple[int, ...], bool, np.dtype]:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            return np.lib.format.read_array_header_1_0(fp)
        if version == (2, 0):
            return np.lib.format.read_array_header_2_0(fp)
        raise ValueError(f".npy format version {version} (only 1.0 and 2.0 are read)")

    def _open(self, key: str):
        if key not in self.keys:
            held = ", ".join(self.keys) or "nothing"
            raise RecordingError(f"{self.path}: field {key} is missing (the file holds {held})")
        return self.zip.open(f"{key}.npy")

    def get(self, key: str) -> object:
        """The member as an array; a pickled 0-d object (a dict, None) as that object."""
        try:
            with self._open(key) as fp:
                _, _, dtype = self._header(fp)
                if dtype.hasobject:
                    value = _NumpyOnlyUnpickler(fp).load()
                    if isinstance(value, np.ndarray) and value.dtype.hasobject and value.ndim == 0:
                        return value.item()
                    return value
            with self._open(key) as fp:
                return np.lib.format.read_array(fp, allow_pickle=False)
        except pickle.UnpicklingError as e:
            raise RecordingError(f"{self.path}: field {key} {e}; only numbers, strings, lists, dicts and numpy "
                                 f"arrays are read from recordings") from e
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise RecordingError(f"{self.path}: field {key} could not be read ({e})") from e

    def frames_of(self, key: str, wanted: Iterable[int]) -> tuple[tuple[int, ...], dict[int, np.ndarray]]:
        """(shape, {i: member[i]}) for a plain array, streamed so a long (N,H,W) stack is never held whole."""
        wanted = set(wanted)
        try:
            with self._open(key) as fp:
                shape, fortran, dtype = self._header(fp)
                if dtype.hasobject or fortran or not shape:
                    raise ValueError(f"is a {'Fortran-order ' if fortran else ''}{dtype} array of shape {shape}; "
                                     f"expected a stack of integer label images")
                per_item = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
                out = {}
                for i in range(min(shape[0], max(wanted, default=-1) + 1)):
                    chunk = fp.read(per_item)
                    if len(chunk) != per_item:
                        raise EOFError(f"ends inside item {i}")
                    if i in wanted:
                        out[i] = np.frombuffer(chunk, dtype=dtype).reshape(shape[1:]).copy()
                return shape, out
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise RecordingError(f"{self.path}: field {key} {e}") from e


# ----------------------------------------------------------------------------------------- small readers


def _number(value: object, where: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise RecordingError(f"{where} must be a number, got {value!r}")
    return float(value)


def _vector(value: object, where: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise RecordingError(f"{where} must be a list of numbers, got {value!r}") from None
    if not np.all(np.isfinite(v)):
        raise RecordingError(f"{where} contains non-finite values: {v.tolist()}")
    return v


def _pose(position: object, orientation: object, where: str) -> np.ndarray:
    """4x4 T from (x,y,z) and a quaternion (x,y,z,w) or euler 'xyz' angles."""
    p, o = _vector(position, f"{where} position"), _vector(orientation, f"{where} orientation")
    if p.shape != (3,):
        raise RecordingError(f"{where} position has {p.size} values; expected x, y, z")
    T = np.eye(4)
    if o.size == 4:
        if np.linalg.norm(o) < 1e-9:
            raise RecordingError(f"{where} orientation is a zero quaternion")
        T[:3, :3] = Rotation.from_quat(o).as_matrix()
    elif o.size == 3:
        T[:3, :3] = Rotation.from_euler("xyz", o).as_matrix()
    else:
        raise RecordingError(f"{where} orientation has {o.size} values; expected a quaternion (x, y, z, w) "
                             f"or euler angles (x, y, z)")
    T[:3, 3] = p
    return T


def _dict(value: object, where: str, keys: Sequence[str]) -> dict:
    if not isinstance(value, dict):
        raise RecordingError(f"{where} must be a dict with {', '.join(keys)}, got {type(value).__name__}")
    missing = [k for k in keys if k not in value]
    if missing:
        raise RecordingError(f"{where} has no {', '.join(missing)} (it has {', '.join(map(str, value)) or 'nothing'})")
    return value


def _frame_paths(folder: Path) -> list[Path]:
    numbered = {int(m.group(1)): p for p in folder.iterdir() if (m := _FRAME_FILE.match(p.name))}
    if not numbered:
        raise RecordingError(f"{folder}: no frame_NNNNNN.npz files; not a FlowControl (robot_io) recording")
    # servo_keep.json and servo_mask.npz index frames by position, which is the file number only without gaps.
    gaps = sorted(set(range(len(numbered))) - set(numbered))
    if gaps:
        raise RecordingError(f"{folder}: frame files must be numbered 0..{len(numbered) - 1} without gaps; "
                             f"frame_{gaps[0]:06d}.npz is missing")
    return [numbered[i] for i in range(len(numbered))]


# ----------------------------------------------------------------------------------------- per-frame state


@dataclass
class _FrameState:
    tcp_pose: np.ndarray
    joint_positions: np.ndarray
    gripper_width: float | None  # None: not recorded
    commanded_pose: np.ndarray | None  # None: relative or no motion command
    gripper_command: int | None  # GRIPPER_OPEN / GRIPPER_CLOSE; None: no command this frame


def _read_action(action: object, where: str) -> tuple[np.ndarray | None, int | None]:
    if action is None:
        return None, None
    action = _dict(action, where, ("motion",))
    motion = action["motion"]
    if not isinstance(motion, (tuple, list, np.ndarray)) or len(motion) != 3:
        raise RecordingError(f"{where} motion must be (position, orientation, gripper), got {motion!r}")
    position, orientation, gripper = motion
    command = None
    if gripper is not None:
        g = _number(gripper, f"{where} gripper")
        if g not in (GRIPPER_OPEN, GRIPPER_CLOSE):
            raise RecordingError(f"{where} gripper is {gripper!r}; expected 1 (open) or -1 (close)")
        command = int(g)
    pose = None
    if action.get("ref") == "abs" and position is not None and orientation is not None:
        pose = _pose(position, orientation, f"{where} motion")
    return pose, command


def _read_state(path: Path) -> _FrameState:
    with _Npz(path) as npz:
        state = _dict(npz.get("robot_state"), f"{path}: robot_state", ("tcp_pos", "tcp_orn", "joint_positions"))
        action = npz.get("action")
    joints = _vector(state["joint_positions"], f"{path}: robot_state joint_positions")
    if joints.size < 1:
        raise RecordingError(f"{path}: robot_state joint_positions is empty")
    width = state.get("gripper_opening_width")
    if width is not None:
        width = _number(width, f"{path}: robot_state gripper_opening_width")
        if not np.isfinite(width):
            width = None
    commanded, command = _read_action(action, f"{path}: action")
    return _FrameState(_pose(state["tcp_pos"], state["tcp_orn"], f"{path}: robot_state tcp"), joints, width,
                       commanded, command)


def _gripper_commands(states: list[_FrameState], folder: Path) -> np.ndarray:
    """Per frame 1 (open) or -1 (close); a frame without a command keeps the one before (the first: the next)."""
    known = [s.gripper_command for s in states]
    first = next((c for c in known if c is not None), None)
    if first is None:
        raise RecordingError(f"{folder}: no frame's action has a gripper command (motion[2] = 1 or -1)")
    out, current = [], first
    for c in known:
        current = current if c is None else c
        out.append(current)
    return np.array(out, dtype=np.int64)


def _gripper_widths(states: list[_FrameState], commands: np.ndarray, open_width_m: float | None,
                    folder: Path) -> tuple[np.ndarray, int]:
    """Widths per frame and how many came from the command because the frame recorded none."""
    missing = [i for i, s in enumerate(states) if s.gripper_width is None]
    if missing and open_width_m is None:
        raise RecordingError(
            f"{folder}: frame_{missing[0]:06d}.npz robot_state has no gripper_opening_width ({len(missing)} of "
            f"{len(states)} frames; robot_io's UR interface records none); pass the fully open width in metres "
            f"(--open-width) to store the commanded gripper instead")
    widths = np.array([s.gripper_width if s.gripper_width is not None
                       else (open_width_m if commands[i] == GRIPPER_OPEN else 0.0)
                       for i, s in enumerate(states)], dtype=np.float64)
    if np.any(widths < 0):
        i = int(np.argmax(widths < 0))
        raise RecordingError(f"{folder}: frame_{i:06d}.npz robot_state gripper_opening_width is negative ({widths[i]})")
    return widths, len(missing)


# ----------------------------------------------------------------------------------------- side files


def _read_camera(folder: Path, image_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, dict]:
    """(K, T_tcp_cam, what was read) for images of image_hw as stored in the frames."""
    path = folder / "camera_info.npz"
    if not path.is_file():
        raise RecordingError(f"{folder}: camera_info.npz is missing (robot_io's recorder writes the gripper camera "
                             f"calibration there: gripper_extrinsic_calibration, gripper_intrinsics)")
    with _Npz(path) as npz:
        extrinsic, intrinsics = npz.get("gripper_extrinsic_calibration"), npz.get("gripper_intrinsics")
    try:
        T = np.asarray(extrinsic, dtype=np.float64)
    except (TypeError, ValueError):
        raise RecordingError(f"{path}: gripper_extrinsic_calibration must be a 4x4 matrix, got {extrinsic!r}") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise RecordingError(f"{path}: gripper_extrinsic_calibration must be a finite 4x4 matrix, got shape {T.shape}")
    where = f"{path}: gripper_intrinsics"
    intr = _dict(intrinsics, where, ("fx", "fy", "cx", "cy"))
    fx, fy, cx, cy = (_number(intr[k], f"{where} {k}") for k in ("fx", "fy", "cx", "cy"))
    w = None if intr.get("width") is None else int(_number(intr["width"], f"{where} width"))
    h = None if intr.get("height") is None else int(_number(intr["height"], f"{where} height"))
    # robot_io's Camera.get_image crops, then resizes; the calibration stays that of the sensor image.
    crop = (None if intr.get("crop_coords") is None
            else [int(v) for v in _vector(intr["crop_coords"], f"{where} crop_coords")])
    if crop is not None:
        if len(crop) != 4:
            raise RecordingError(f"{where} crop_coords must be [row0, row1, col0, col1], got {crop}")
        r0, r1, c0, c1 = crop
        cx, cy, w, h = cx - c0, cy - r0, c1 - c0, r1 - r0
    resize = (None if intr.get("resize_resolution") is None
              else [int(v) for v in _vector(intr["resize_resolution"], f"{where} resize_resolution")])
    if resize is not None:
        if len(resize) != 2:
            raise RecordingError(f"{where} resize_resolution must be [width, height], got {resize}")
        new_w, new_h = resize
        if w is None or h is None:
            raise RecordingError(f"{where} has resize_resolution but no width and height to scale from")
        sx, sy = new_w / w, new_h / h
        # Pixel centres scale about the image corner, as in cv2.resize: x' = (x + 0.5) * s - 0.5.
        fx, fy, cx, cy = fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5
        w, h = new_w, new_h
    if w is not None and h is not None and (h, w) != image_hw:
        raise RecordingError(f"{where} describes {w}x{h} images (after crop and resize); the frames are "
                             f"{image_hw[1]}x{image_hw[0]}")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    distortion = intr.get("dist_coeffs")
    read = {"dist_coeffs_ignored": None if distortion is None else _vector(distortion, f"{where} dist_coeffs").tolist(),
            "crop_coords": crop, "resize_resolution": resize}
    return K, T, read


@dataclass(frozen=True)
class _Kept:
    frame: int
    flowcontrol_name: str
    skip: bool


def _read_keep(folder: Path, num_frames: int) -> list[_Kept]:
    path = folder / "servo_keep.json"
    if not path.is_file():
        raise RecordingError(f"{folder}: servo_keep.json is missing; FlowControl's demonstration segmentation "
                             f"(demo_segment/Segment_Color) chooses the keyframes and writes it")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise RecordingError(f"{path}: not readable JSON ({e})") from e
    if not isinstance(data, dict) or not data:
        raise RecordingError(f"{path}: must be a non-empty JSON object {{frame: {{name, skip, ...}}}}")
    kept = []
    for key, entry in data.items():
        try:
            frame = int(key)
        except ValueError:
            raise RecordingError(f"{path}: key {key!r} is not a frame number") from None
        if not 0 <= frame < num_frames:
            raise RecordingError(f"{path}: keyframe {frame} is outside the recording's frames 0..{num_frames - 1}")
        if not isinstance(entry, dict) or not isinstance(entry.get("skip"), bool):
            raise RecordingError(f"{path}: entry {key} needs a boolean skip (true: FlowControl does not servo "
                                 f"there), got {entry!r}")
        kept.append(_Kept(frame, str(entry.get("name", "")), entry["skip"]))
    return sorted(kept, key=lambda k: k.frame)


def _read_masks(folder: Path, frames: Sequence[int], num_frames: int,
                image_hw: tuple[int, int]) -> dict[int, tuple[np.ndarray, int]]:
    """{frame: (foreground mask, foreground label)} for the wanted frames."""
    path = folder / "servo_mask.npz"
    if not path.is_file():
        raise RecordingError(f"{folder}: servo_mask.npz is missing; FlowControl's demonstration segmentation writes "
                             f"the keyframes' foreground masks there (mask, fg)")
    with _Npz(path) as npz:
        try:
            fg = np.asarray(npz.get("fg")).reshape(-1).astype(np.int64, casting="same_kind")
        except TypeError:
            raise RecordingError(f"{path}: field fg must hold one integer label per frame") from None
        shape, labels = npz.frames_of("mask", frames)
    if shape != (num_frames, *image_hw) or len(fg) != num_frames:
        raise RecordingError(f"{path}: mask has shape {shape} and fg {len(fg)} labels; expected one "
                             f"{image_hw[0]}x{image_hw[1]} label image and one label per frame ({num_frames})")
    return {f: (labels[f] == fg[f], int(fg[f])) for f in frames}


def _read_images(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(rgb uint8, depth float32 metres with 0 = invalid) of one frame."""
    with _Npz(path) as npz:
        rgb, counts = npz.get("rgb_gripper"), npz.get("depth_gripper")
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise RecordingError(f"{path}: rgb_gripper must be an (H,W,3) uint8 image, got "
                             f"{getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}")
    if not isinstance(counts, np.ndarray) or counts.dtype != np.uint16:
        raise RecordingError(f"{path}: depth_gripper has dtype {getattr(counts, 'dtype', type(counts).__name__)}; "
                             f"expected uint16 counts of {DEPTH_MAX_M:g} m / {DEPTH_FULL_SCALE} (robot_io's recorder)")
    if counts.shape != rgb.shape[:2]:
        raise RecordingError(f"{path}: depth_gripper is {counts.shape}, rgb_gripper {rgb.shape[:2]}; expected equal")
    depth = counts.astype(np.float64) / DEPTH_FULL_SCALE * DEPTH_MAX_M
    # Full scale is where the recorder clipped everything at or beyond DEPTH_MAX_M: the true depth is unknown.
    depth[(counts == 0) | (counts == DEPTH_FULL_SCALE)] = 0.0
    return rgb, depth.astype(np.float32)


# ----------------------------------------------------------------------------------------- keyframes


def _keyframe_gripper_actions(commands: np.ndarray, frames: Sequence[int], folder: Path) -> list[str]:
    """For each keyframe the gripper change commanded between it and the next keyframe ("none" if there is none)."""
    changes = np.flatnonzero(commands[1:] != commands[:-1])  # the command changes after frame i
    ends = [*frames[1:], len(commands) - 1]
    out = []
    for start, end in zip(frames, ends):
        inside = changes[(changes >= start) & (changes < end)]
        if len(inside) > 1:
            raise RecordingError(f"{folder}: the gripper command changes {len(inside)} times between keyframes "
                                 f"{start} and {end} (after frames {inside.tolist()}); servo_keep.json must keep a "
                                 f"frame before each change")
        out.append("none" if not len(inside) else
                   "open" if commands[inside[0] + 1] == GRIPPER_OPEN else "close")
    return out


def _gripper_names_hold(names: Sequence[str], actions: Sequence[str], both_ways: bool) -> bool:
    """Keyframes named gripper_close / gripper_open close / open there (and, both_ways, only they do)."""
    for name, action in zip(names, actions):
        if name in _GRIPPER_NAMES and _GRIPPER_NAMES[name] != action:
            return False
        if both_ways and action != "none" and _GRIPPER_NAMES.get(name) != action:
            return False
    return True


def _choose_names(task: str, actions: list[str], given: Sequence[str] | None,
                  folder: Path) -> tuple[list[str], str, str]:
    """(names, "given" | "expert" | "generic", why)."""
    count = len(actions)
    if given is not None:
        given = [n.strip() for n in given]
        if len(given) != count or not all(given):
            raise RecordingError(f"{folder}: {len(given)} names given for {count} kept keyframes; give one "
                                 f"non-empty name per keyframe of servo_keep.json, in frame order")
        if not _gripper_names_hold(given, actions, both_ways=False):
            raise RecordingError(f"{folder}: the names {given} put gripper_close / gripper_open where the "
                                 f"recording's gripper does not do that (its actions: {actions})")
        return given, "given", "names given by the caller"
    expert = list(expert_keyframe_names(task))
    if count == len(expert) and _gripper_names_hold(expert, actions, both_ways=True):
        return expert, "expert", (f"the {task} expert's keyframe names (same count, gripper changes at its "
                                  f"gripper keyframes)")
    if count == len(expert):
        why = (f"the recording keeps {count} keyframes like the {task} expert, but its gripper actions {actions} do "
               f"not fall on the expert's gripper_close / gripper_open")
    else:
        why = f"the recording keeps {count} keyframes; the {task} expert records {len(expert)} ({', '.join(expert)})"
    width = max(2, len(str(count - 1)))
    generic = [f"keyframe_{i:0{width}d}" for i in range(count)]
    return generic, "generic", f"{why}; pass names to let the 2- and 3-part partitions cut it"


# ----------------------------------------------------------------------------------------- entry points


@dataclass
class ImportedRecording:
    """A demonstration read from a recording, with how its keyframes were named and what the bank should record."""

    demo: Demonstration
    naming: str  # "expert", "given" or "generic"
    naming_reason: str
    usable_partitions: list[int]
    provenance: dict = field(default_factory=dict)


def read_flowcontrol_recording(folder: str | Path, *, target_object: str, robot: str = "ur3",
                               task: str = "shape_sort", names: Sequence[str] | None = None,
                               open_width_m: float | None = None,
                               control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
                               software_version: str = "") -> ImportedRecording:
    """Read the recording in folder (layout in the module docstring); RecordingError names what does not fit."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"recording folder {folder} does not exist")
    if robot not in ROBOTS:
        raise RecordingError(f"unknown robot '{robot}'; choose one of: {', '.join(ROBOTS)}")
    expert_keyframe_names(task)  # an unknown task fails here, before any file is read
    if not control_rate_hz > 0:
        raise RecordingError(f"the control rate must be positive, got {control_rate_hz}")
    if open_width_m is not None and not open_width_m > 0:
        raise RecordingError(f"the open gripper width must be positive metres, got {open_width_m}")

    paths = _frame_paths(folder)
    n = len(paths)
    kept = _read_keep(folder, n)
    frames = [k.frame for k in kept]
    images = {f: _read_images(paths[f]) for f in frames}
    image_hw = images[frames[0]][0].shape[:2]
    for f in frames:
        if images[f][0].shape[:2] != image_hw:
            raise RecordingError(f"{paths[f]}: rgb_gripper is {images[f][0].shape[:2]}; keyframe {frames[0]}'s is "
                                 f"{image_hw}")
    K, T_tcp_cam, camera_read = _read_camera(folder, image_hw)
    masks = _read_masks(folder, frames, n, image_hw)

    states = [_read_state(p) for p in paths]
    poses = np.stack([s.tcp_pose for s in states])
    dof = {s.joint_positions.size for s in states}
    if len(dof) != 1:
        raise RecordingError(f"{folder}: robot_state joint_positions change length between frames ({sorted(dof)})")
    commands = _gripper_commands(states, folder)
    widths, widths_from_command = _gripper_widths(states, commands, open_width_m, folder)
    goals = np.stack([s.commanded_pose if s.commanded_pose is not None else poses[min(i + 1, n - 1)]
                      for i, s in enumerate(states)])

    actions = _keyframe_gripper_actions(commands, frames, folder)
    kf_names, naming, why = _choose_names(task, actions, names, folder)
    try:
        keyframes = []
        for i, (k, name, action) in enumerate(zip(kept, kf_names, actions)):
            rgb, depth = images[k.frame]
            mask, fg = masks[k.frame]
            rel = np.eye(4) if i == 0 else np.linalg.inv(poses[kept[i - 1].frame]) @ poses[k.frame]
            keyframes.append(Keyframe(
                frame=k.frame, name=name, kind="skip" if k.skip else "servo", gripper_action=action,
                rel_motion=rel, rgb=rgb, depth=depth, mask=mask, mask_label=f"object_{fg}" if fg >= 0 else "none"))
        demo = Demonstration(
            robot=robot, task=task, target_object=target_object, seed=0, control_rate_hz=control_rate_hz,
            intrinsics=K, T_tcp_cam=T_tcp_cam, tcp_poses=poses, gripper_opening=widths,
            joint_positions=np.stack([s.joint_positions for s in states]), action_tcp_goal=goals,
            action_gripper=(commands == GRIPPER_OPEN).astype(np.float64), keyframes=keyframes,
            software_version=software_version)
    except FieldError as e:
        raise RecordingError(f"{folder}: as a demonstration, {e}") from e
    check_demo(demo, f"{folder} (as imported)")

    usable = []
    for parts in PARTITIONS:
        try:
            partition_names(kf_names, task, "imported", parts)
            usable.append(parts)
        except BankError:
            pass  # this partition needs keyframe names the demo does not have
    provenance = {
        "format": FORMAT,
        "source": str(folder.resolve()),
        "frames": n,
        "keyframe_frames": frames,
        "flowcontrol_keyframe_names": [k.flowcontrol_name for k in kept],
        "naming": naming,
        "depth_max_m": DEPTH_MAX_M,
        "control_rate_hz": control_rate_hz,
        "goals_commanded": int(sum(s.commanded_pose is not None for s in states)),
        "gripper_widths_from_command": widths_from_command,
        **camera_read,
    }
    env_info = folder / "env_info.json"
    if env_info.is_file():
        try:
            provenance["recorded_at"] = json.loads(env_info.read_text(encoding="utf-8")).get("time")
        except (OSError, ValueError, AttributeError):
            pass  # the recording time is a courtesy; a damaged env_info.json does not stop the import
    return ImportedRecording(demo, naming, why, usable, provenance)


def import_flowcontrol_recording(folder: str | Path, bank_folder: str | Path, *, robot: str = "ur3",
                                 **options) -> tuple[str, ImportedRecording]:
    """Read the recording and add it to the bank; bank.json "imports" records where each imported demo came from.

    options are read_flowcontrol_recording's keyword arguments.
    """
    bank = Bank(bank_folder)
    for demo_id in bank.ids:
        other = read_header(bank.path(demo_id)).robot
        if other != robot:
            # A bank serves one robot (episodes refuse mixed banks).
            raise RecordingError(f"bank {bank.folder} holds {other} demos ({demo_id}); this import is for the "
                                 f"{robot}: choose another --out or --robot")
    imported = read_flowcontrol_recording(folder, robot=robot, **options)
    demo_id = bank.add(imported.demo)
    imports = dict((bank.info() or {}).get("imports", {}))
    imports[demo_id] = imported.provenance
    bank.write_info(imports=imports)
    return demo_id, imported
