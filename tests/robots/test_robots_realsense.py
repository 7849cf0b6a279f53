"""The RealSense camera layer without a camera: librealsense's own software_device, shaped like a D435 (colour rgb8
and depth z16 sensors at 848x480, an extrinsic between them, a depth-units option), fed frames rendered by the
simulator, and what `RealSenseCamera` makes of them checked against the simulator's truth."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

try:
    import pyrealsense2 as rs
except ImportError as e:   # not installed, or its libusb-1.0 is missing
    pytest.skip(f"pyrealsense2 cannot be imported ({e}): pip install -e '.[real]' and apt-get install libusb-1.0-0",
                allow_module_level=True)

from robots.camera import backproject, project
from robots.errors import CameraError
from robots.real.realsense import CropResize, RealSenseCamera
from robots.sim.camera import WristCamera, projection_from_intrinsics
from robots.sim.tasks import make_env

STREAM_W, STREAM_H, FPS = 848, 480, 30
# D435-like intrinsics at 848x480: the colour camera's ~69 deg and the depth camera's wider ~90 deg horizontal field,
# principal points off-centre and fx != fy, so a crop or scale slip shows.
COLOUR_K = np.array([[611.2, 0.0, 423.7], [0.0, 610.8, 241.9], [0.0, 0.0, 1.0]])
DEPTH_K = np.array([[421.3, 0.0, 425.1], [0.0, 421.3, 238.6], [0.0, 0.0, 1.0]])
DEPTH_IN_COLOUR = np.array([-0.015, 0.0, 0.0])   # the depth camera 15 mm left of the colour camera, as on a D435
DEPTH_UNITS = 1e-4                               # 100 um, not the D435's default 1 mm: the scale must be read
# librealsense keeps intrinsics as float32: the K the device reports is COLOUR_K rounded so.
COLOUR_K_ON_DEVICE = COLOUR_K.astype(np.float32).astype(np.float64)
FRAME_MS = 1000.0 / FPS
SHORT_TIMEOUT_S = 0.3


def _rs_intrinsics(K: np.ndarray, coeffs=(0.0,) * 5) -> rs.intrinsics:
    intrinsics = rs.intrinsics()
    intrinsics.width, intrinsics.height = STREAM_W, STREAM_H
    intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    intrinsics.model = rs.distortion.brown_conrady if any(coeffs) else rs.distortion.none
    intrinsics.coeffs = list(coeffs)
    return intrinsics


class SoftwareD435:
    """A librealsense software_device with a D435's two sensors; `feed` injects one frame per stream."""

    def __init__(self, depth_K=COLOUR_K, depth_in_colour=(0.0, 0.0, 0.0), colour_coeffs=(0.0,) * 5):
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, "Software D435")
        self.device.register_info(rs.camera_info.serial_number, "SIM-0001")
        self.depth_sensor = self.device.add_sensor("Stereo Module")
        self.colour_sensor = self.device.add_sensor("RGB Camera")
        self.depth_profile = self.depth_sensor.add_video_stream(
            self._stream(rs.stream.depth, rs.format.z16, 2, _rs_intrinsics(depth_K), uid=1))
        self.colour_profile = self.colour_sensor.add_video_stream(
            self._stream(rs.stream.color, rs.format.rgb8, 3, _rs_intrinsics(COLOUR_K, colour_coeffs), uid=2))
        self.depth_sensor.add_read_only_option(rs.option.depth_units, DEPTH_UNITS)
        extrinsics = rs.extrinsics()
        extrinsics.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        extrinsics.translation = [float(t) for t in depth_in_colour]
        # p_colour = R p_depth + t: t is where the depth camera's centre is in the colour camera's frame.
        self.depth_profile.register_extrinsics_to(self.colour_profile, extrinsics)

    @staticmethod
    def _stream(kind, fmt, bytes_per_pixel: int, intrinsics, uid: int) -> rs.video_stream:
        stream = rs.video_stream()
        stream.type, stream.fmt, stream.bpp, stream.index, stream.uid = kind, fmt, bytes_per_pixel, 0, uid
        stream.width, stream.height, stream.fps, stream.intrinsics = STREAM_W, STREAM_H, FPS, intrinsics
        return stream

    def feed(self, rgb: np.ndarray | None, depth_m: np.ndarray | None, frame_number: int,
             timestamp_ms: float | None = None, domain=rs.timestamp_domain.hardware_clock) -> None:
        """One colour and one depth frame (either may be None: not sent), stamped alike."""
        timestamp_ms = frame_number * FRAME_MS if timestamp_ms is None else timestamp_ms
        if depth_m is not None:
            self._inject(self.depth_sensor, self.depth_profile, z16(depth_m), 2, frame_number, timestamp_ms, domain)
        if rgb is not None:
            self._inject(self.colour_sensor, self.colour_profile, rgb, 3, frame_number, timestamp_ms, domain)

    @staticmethod
    def _inject(sensor, profile, pixels, bytes_per_pixel, frame_number, timestamp_ms, domain) -> None:
        frame = rs.software_video_frame()
        frame.pixels = np.ascontiguousarray(pixels)
        frame.stride, frame.bpp = STREAM_W * bytes_per_pixel, bytes_per_pixel
        frame.timestamp, frame.domain = timestamp_ms, domain
        frame.frame_number, frame.profile = frame_number, profile.as_video_stream_profile()
        frame.depth_units = DEPTH_UNITS
        sensor.on_video_frame(frame)


def z16(depth_m: np.ndarray) -> np.ndarray:
    return np.round(depth_m / DEPTH_UNITS).astype(np.uint16)


@dataclasses.dataclass
class SimViews:
    rgb: np.ndarray                 # colour camera at 848x480 with COLOUR_K
    depth: np.ndarray               # its exact depth
    segmentation: np.ndarray
    depth_camera_depth: np.ndarray  # the depth camera (DEPTH_K, DEPTH_IN_COLOUR) at 848x480
    render_with_K: Callable         # (K, width, height) -> SimRender from the colour camera's pose
    target_id: int                  # the target shape's body id in the segmentation


@pytest.fixture(scope="module")
def sim() -> SimViews:
    env = make_env("shape_sort", "ur3", realism="ideal")
    env.reset(seed=1)
    try:
        robot, spec = env.robot, env.robot.spec.camera
        T_world_colour = robot.tcp_pose() @ robot.realism.T_tcp_cam
        T_colour_depth = np.eye(4)
        T_colour_depth[:3, 3] = DEPTH_IN_COLOUR

        def render_with_K(K, width, height, T_world_cam=T_world_colour):
            camera = WristCamera(dataclasses.replace(spec, width=width, height=height), robot.client)
            return camera.render(T_world_cam, projection=projection_from_intrinsics(K, width, height, spec.near,
                                                                                   spec.far))

        colour = render_with_K(COLOUR_K, STREAM_W, STREAM_H)
        depth_view = render_with_K(DEPTH_K, STREAM_W, STREAM_H, T_world_colour @ T_colour_depth)
        yield SimViews(colour.frame.rgb, colour.frame.depth, colour.segmentation, depth_view.frame.depth,
                       render_with_K, env.truth.object_ids[env.truth.target])
    finally:
        env.close()


def _open(device: SoftwareD435, width=256, height=256, **kwargs) -> RealSenseCamera:
    return RealSenseCamera(device.device, width, height, fps=FPS, stream_size=(STREAM_W, STREAM_H),
                           timeout_s=SHORT_TIMEOUT_S, **kwargs)


def _first_frame(device: SoftwareD435, camera: RealSenseCamera, sim: SimViews, depth=None):
    """librealsense's syncer passes each stream's very first frame on alone (it has not seen the other stream yet),
    so the first pair never makes a frameset: prime with frame 0, read frame 1."""
    depth = sim.depth if depth is None else depth
    device.feed(sim.rgb, depth, 0)
    device.feed(sim.rgb, depth, 1)
    return camera.read()


# --------------------------------------------------------------------------------------------- geometry, no device


def test_crop_resize_of_a_d435_stream_to_the_bank_size():
    plan = CropResize.centred(848, 480, 256, 256)
    assert (plan.x0, plan.y0, plan.crop_width, plan.crop_height) == (184, 0, 480, 480)
    K = CropResize.centred(848, 480, 256, 256).intrinsics(COLOUR_K)
    s = 256 / 480
    np.testing.assert_allclose(K, [[611.2 * s, 0, (423.7 - 184 + 0.5) * s - 0.5],
                                   [0, 610.8 * s, (241.9 + 0.5) * s - 0.5], [0, 0, 1]], rtol=0, atol=1e-12)
    # A 4:3 stream loses columns, a portrait one rows; at the stream's own size nothing changes.
    assert CropResize.centred(640, 480, 240, 240).x0 == 80
    assert CropResize.centred(480, 848, 256, 256).y0 == 184
    np.testing.assert_array_equal(CropResize.centred(848, 480, 848, 480).intrinsics(COLOUR_K), COLOUR_K)


def test_nearest_depth_resize_only_picks_measured_depths():
    rng = np.random.default_rng(0)
    depth = rng.choice([0.0, 0.3, 0.7], size=(480, 848)).astype(np.float32)
    out = CropResize.centred(848, 480, 256, 256).depth(depth)
    assert out.shape == (256, 256)
    assert set(np.unique(out)) <= set(np.unique(depth))
    # Output pixel centre (i + 0.5) * 480 / 256 - 0.5 in the crop is nearest to crop pixel floor((i + 0.5) * 480 / 256).
    np.testing.assert_array_equal(out[10, 20], depth[int(10.5 * 480 / 256), 184 + int(20.5 * 480 / 256)])


# ------------------------------------------------------------------------------------ the software device, the sim


def test_the_camera_reports_the_devices_intrinsics_scaled_and_cropped(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        np.testing.assert_array_equal(camera.stream_K, COLOUR_K_ON_DEVICE)
        assert camera.depth_scale == pytest.approx(DEPTH_UNITS, rel=1e-6)   # librealsense keeps it as a float32
        stamped = _first_frame(device, camera, sim)
    s = 256 / 480
    (fx, _, cx), (_, fy, cy) = COLOUR_K_ON_DEVICE[:2]
    expected = np.array([[fx * s, 0.0, (cx - 184 + 0.5) * s - 0.5], [0.0, fy * s, (cy + 0.5) * s - 0.5],
                         [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(stamped.frame.K, expected, rtol=0, atol=1e-9)
    assert stamped.frame.K.dtype == np.float64
    assert stamped.frame.rgb.shape == (256, 256, 3) and stamped.frame.rgb.dtype == np.uint8
    assert stamped.frame.depth.shape == (256, 256) and stamped.frame.depth.dtype == np.float32
    assert stamped.frame_number == 1 and stamped.timestamp == pytest.approx(FRAME_MS / 1e3)


def test_for_robot_uses_the_robot_datas_frame_size(sim):
    device = SoftwareD435()
    with RealSenseCamera.for_robot("ur3", device.device, fps=FPS, stream_size=(STREAM_W, STREAM_H)) as camera:
        assert camera.size == (256, 256)     # robots/data/ur3.yaml camera width x height


def test_identity_alignment_keeps_depth_and_colour_where_they_were(sim):
    """Same intrinsics, identity extrinsics, no resize: colour passes through bit for bit; aligned depth is the
    input wherever librealsense's align wrote a depth."""
    device = SoftwareD435()
    with _open(device, STREAM_W, STREAM_H) as camera:
        frame = _first_frame(device, camera, sim).frame
    np.testing.assert_array_equal(frame.rgb, sim.rgb)
    np.testing.assert_array_equal(frame.K, COLOUR_K_ON_DEVICE)
    truth = z16(sim.depth) * np.float32(camera.depth_scale)
    written = frame.depth > 0
    # align splats each depth pixel over the colour pixels its corners project to; with a one-to-one mapping the
    # corners land on pixel borders and rounding leaves a lattice of unwritten pixels (6 % of this view in 2.59.1).
    assert written.mean() > 0.9
    agree = np.abs(frame.depth - truth) <= 1e-6
    assert agree[written].mean() > 0.9999     # the rest: a few pixels on depth edges took the neighbour's depth


def test_depth_in_metres_matches_the_render_within_z16_quantisation(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        frame = _first_frame(device, camera, sim).frame
    # The simulator's depth at the output pixels' nearest stream pixels (computed here independently).
    rows = np.floor((np.arange(256) + 0.5) * 480 / 256).astype(int)
    cols = 184 + np.floor((np.arange(256) + 0.5) * 480 / 256).astype(int)
    truth = sim.depth[np.ix_(rows, cols)]
    written = frame.depth > 0
    assert written.mean() > 0.9
    error = np.abs(frame.depth - truth)[written]
    assert np.mean(error <= DEPTH_UNITS / 2 + 1e-6) > 0.999
    assert np.all(truth[~written] > 0)      # unwritten pixels are align's lattice, reported as 0 = invalid


def test_offset_depth_camera_is_aligned_onto_the_colour_camera(sim):
    """A D435's layout: depth from a wider camera 15 mm to the left; after alignment, the depth the colour camera
    would have measured itself. On the target shape (depth edges all round) the extrinsic must be used, and with the
    right sign."""
    on_target = sim.segmentation == sim.target_id

    def aligned_depth(depth_in_colour):
        device = SoftwareD435(depth_K=DEPTH_K, depth_in_colour=depth_in_colour)
        with _open(device, STREAM_W, STREAM_H) as camera:
            return _first_frame(device, camera, sim, depth=sim.depth_camera_depth).frame.depth

    depth = aligned_depth(DEPTH_IN_COLOUR)
    written = depth > 0
    assert written.mean() > 0.98            # the rest: what the depth camera cannot see from 15 mm away
    within_1mm = np.abs(depth - sim.depth) <= 0.001
    assert within_1mm[written].mean() > 0.99
    assert within_1mm[written & on_target].mean() > 0.9
    wrong_sign = aligned_depth(-DEPTH_IN_COLOUR)
    assert (np.abs(wrong_sign - sim.depth) <= 0.001)[(wrong_sign > 0) & on_target].mean() < 0.5
    assert (np.abs(sim.depth_camera_depth - sim.depth) <= 0.001)[on_target].mean() < 0.5   # not aligned at all


def test_resized_frame_is_what_a_camera_with_the_new_K_sees(sim):
    """Render the scene directly at 256x256 with the K the camera reports: the camera's resized depth agrees with it,
    and its colour agrees better than with K off by a quarter pixel either way (a missed half-pixel term shows)."""
    device = SoftwareD435()
    with _open(device) as camera:
        frame = _first_frame(device, camera, sim).frame
    direct = sim.render_with_K(frame.K, 256, 256).frame
    written = frame.depth > 0
    depth_error = np.abs(frame.depth - direct.depth)[written]
    assert np.median(depth_error) < 1e-4 and np.mean(depth_error < 0.002) > 0.995

    def colour_error(rgb):
        return np.abs(frame.rgb.astype(float) - rgb).mean()

    for axis in (0, 1):
        for shift in (-0.25, 0.25):
            shifted_K = frame.K.copy()
            shifted_K[axis, 2] += shift
            assert colour_error(direct.rgb) < colour_error(sim.render_with_K(shifted_K, 256, 256).frame.rgb)


def test_a_known_point_projects_to_the_same_pixel_with_both_Ks(sim):
    """The target shape's surface point at its image centroid (sim truth: segmentation and exact depth)."""
    device = SoftwareD435()
    with _open(device) as camera:
        frame = _first_frame(device, camera, sim).frame
        stream_K = camera.stream_K
    v, u = np.argwhere(sim.segmentation == sim.target_id).mean(axis=0).round().astype(int)
    point = backproject(np.array([u]), np.array([v]), sim.depth[v, u][None], COLOUR_K)
    u_stream, v_stream = project(point, stream_K)[0]
    u_out, v_out = project(point, frame.K)[0]
    s = 256 / 480
    assert (u_stream, v_stream) == pytest.approx((u, v), abs=1e-3)     # the device's K is float32
    assert (u_out, v_out) == pytest.approx(((u_stream - 184 + 0.5) * s - 0.5, (v_stream + 0.5) * s - 0.5), abs=1e-9)
    # In the camera's output and in a direct 256x256 render, that pixel is the target shape at the point's depth.
    pixel = (int(round(v_out)), int(round(u_out)))
    assert sim.render_with_K(frame.K, 256, 256).segmentation[pixel] == sim.target_id
    assert frame.depth[pixel] == pytest.approx(point[0, 2], abs=0.003)


# ------------------------------------------------------------------------------------------ stale or missing frames


def test_nothing_fed_is_an_error(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        with pytest.raises(CameraError, match="no new colour\\+depth frame within 300 ms"):
            camera.read()
        _first_frame(device, camera, sim)
        with pytest.raises(CameraError, match="no new colour\\+depth frame"):
            camera.read()           # the frame already read is not handed out again


def test_a_repeated_or_backward_frame_number_is_stale(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        _first_frame(device, camera, sim)
        device.feed(sim.rgb, sim.depth, 1, timestamp_ms=2 * FRAME_MS)     # frame #1 again, a new timestamp
        with pytest.raises(CameraError, match="stale frame: colour frame number, depth frame number did not"):
            camera.read()
        device.feed(sim.rgb, sim.depth, 5)
        assert camera.read().frame_number == 5                              # a new frame reads again
        device.feed(sim.rgb, sim.depth, 3, timestamp_ms=6 * FRAME_MS)     # the number went back
        with pytest.raises(CameraError, match="stale frame"):
            camera.read()


def test_a_timestamp_that_did_not_advance_is_an_error(sim):
    """librealsense's syncer pairs by timestamp: frames that repeat the last timestamp come out unpaired, and the
    read finds no new frame."""
    device = SoftwareD435()
    with _open(device) as camera:
        _first_frame(device, camera, sim)
        device.feed(sim.rgb, sim.depth, 2, timestamp_ms=FRAME_MS)
        with pytest.raises(CameraError, match="came without its partner"):
            camera.read()


def test_colour_without_depth_is_an_error(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        _first_frame(device, camera, sim)
        device.feed(sim.rgb, None, 2)
        with pytest.raises(CameraError, match="no new colour\\+depth frame"):
            camera.read()


# ----------------------------------------------------------------------------------------------- what cannot open


def test_an_unknown_serial_names_what_is_connected():
    with pytest.raises(CameraError, match="no RealSense camera with serial 123 is connected"):
        RealSenseCamera("123", 256, 256)


def test_a_missing_stream_mode_lists_the_offered_ones():
    device = SoftwareD435()
    with pytest.raises(CameraError, match="has no color stream 640x480 rgb8 @ 30 fps; it offers: 848x480 rgb8 @ 30"):
        RealSenseCamera(device.device, 256, 256, stream_size=(640, 480))


def test_a_distorted_colour_stream_is_refused():
    device = SoftwareD435(colour_coeffs=(0.1, -0.05, 0.0, 0.0, 0.0))
    with pytest.raises(CameraError, match="lens distortion"):
        _open(device)
