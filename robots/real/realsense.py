"""The wrist Intel RealSense (a D435 on the real cell) as the project's camera.

Colour and depth stream from the device, depth is aligned to colour by librealsense (`rs.align`), and each frame is
centre-cropped to the bank's aspect and resized to its frame size with K adjusted exactly: what comes out is the
project's one `CameraFrame` (uint8 RGB, float32 metres with 0 = invalid, float64 K) and the frame's timestamp.

A camera is opened from a serial number (a connected camera) or from any `rs.device`, such as librealsense's
`software_device` fed with simulator frames in the tests. Both take the same path: the device's colour and depth
sensors started into one `rs.syncer`, so what the tests prove is what runs on the cell. (`rs.pipeline` is not used:
in pyrealsense2 2.59 a software device added to a context with `add_to` is not listed by it, so no pipeline can
select one.)

Pixel coordinates are librealsense's and OpenCV's alike: integer (u, v) is the centre of a pixel.

Time: a colour frame reaches the host 60-140 ms after its exposure (robots/data/realism/realistic.yaml,
`colour.latency_s`). Each frame says when it was captured on the host's clock (`StampedFrame.captured_at`, on the
clock of `now()`): with global time on (the D400 default, turned on here where a sensor offers it) librealsense
converts the camera's own clock to the host's; a stamp of the host's arrival time (no frame metadata) is moved back
by the largest latency, so a frame is never taken for newer than it is. `read(captured_after=t)` skips older frames.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from robots.camera import CameraFrame
from robots.config import RobotSpec, load_robot_spec
from robots.errors import CameraError, CompservoError

try:
    import pyrealsense2 as rs
except ImportError:  # the `real` extra is optional: nothing in the simulator needs it
    rs = None

# The D435's recommended depth mode; its colour camera streams the same size, so depth aligns without resampling.
D435_STREAM_SIZE = (848, 480)
DEFAULT_TIMEOUT_S = 1.0
# The most a colour frame lags its capture: the upper end of Intel's 100-140 ms (librealsense issue #1242).
MAX_COLOUR_LATENCY_S = 0.14


@dataclass(frozen=True)
class CropResize:
    """A centre crop of the stream image to the output aspect, then a resize to the output size (width x height)."""
    x0: int
    y0: int
    crop_width: int
    crop_height: int
    width: int
    height: int

    @classmethod
    def centred(cls, stream_width: int, stream_height: int, width: int, height: int) -> CropResize:
        if min(stream_width, stream_height, width, height) <= 0:
            raise CompservoError(f"image sizes must be positive, got {stream_width}x{stream_height} "
                                 f"-> {width}x{height}")
        # Keep all of the side that limits the aspect. The crop is whole pixels, so the x and y scales may differ by a
        # hair; intrinsics() uses each as it is.
        if stream_width * height >= stream_height * width:
            crop_height = stream_height
            crop_width = min(stream_width, round(stream_height * width / height))
        else:
            crop_width = stream_width
            crop_height = min(stream_height, round(stream_width * height / width))
        return cls((stream_width - crop_width) // 2, (stream_height - crop_height) // 2, crop_width, crop_height,
                   width, height)

    @property
    def scale(self) -> tuple[float, float]:
        """(sx, sy): output pixels per stream pixel."""
        return self.width / self.crop_width, self.height / self.crop_height

    def intrinsics(self, K: np.ndarray) -> np.ndarray:
        """K of the output image. Pixel centres map as u' = (u - x0 + 0.5) sx - 0.5 (v alike), the mapping of the
        resizes below, so a point projects with the new K where the resized image shows it."""
        sx, sy = self.scale
        to_output = np.array([[sx, 0.0, (0.5 - self.x0) * sx - 0.5],
                              [0.0, sy, (0.5 - self.y0) * sy - 0.5],
                              [0.0, 0.0, 1.0]])
        return to_output @ np.asarray(K, dtype=np.float64)

    def _crop(self, image: np.ndarray) -> np.ndarray:
        return image[self.y0:self.y0 + self.crop_height, self.x0:self.x0 + self.crop_width]

    def colour(self, rgb: np.ndarray) -> np.ndarray:
        crop = self._crop(rgb)
        if (self.crop_width, self.crop_height) == (self.width, self.height):
            return crop.copy()  # the caller's frame must not share memory with librealsense's buffer
        # Shrinking, INTER_AREA averages each output pixel's footprint (no aliasing); both it and INTER_LINEAR map
        # pixel centres as intrinsics() does.
        shrinking = self.crop_width >= self.width and self.crop_height >= self.height
        return cv2.resize(crop, (self.width, self.height),
                          interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)

    def depth(self, depth: np.ndarray) -> np.ndarray:
        # Nearest neighbour: every output depth is one measured depth. Averaging would invent a surface between the
        # two sides of an edge and depth next to invalid (0) pixels.
        cols = self.x0 + np.floor((np.arange(self.width) + 0.5) * self.crop_width / self.width).astype(np.intp)
        rows = self.y0 + np.floor((np.arange(self.height) + 0.5) * self.crop_height / self.height).astype(np.intp)
        return depth[np.ix_(rows, cols)]


@dataclass(frozen=True)
class StampedFrame:
    """One camera frame and when it was taken."""
    frame: CameraFrame
    timestamp: float     # seconds: librealsense's colour frame timestamp (its domain is the device's)
    frame_number: int    # the colour frame's number
    captured_at: float | None = None   # seconds on the camera's `now()` clock; None: unknown (the camera's own clock)


class RealSenseCamera:
    """Colour and depth aligned to colour from one RealSense device, at the bank's frame size.

    `device`: a serial number (a connected camera) or an `rs.device` (e.g. an `rs.software_device`). The device
    streams colour rgb8 and depth z16 at `stream_size` and `fps`; `read()` returns frames of width x height.
    A read that gets no new colour+depth frame within the timeout, or a frame whose number or timestamp did not
    advance, raises CameraError: the caller never gets the last frame again as if it were new.
    """

    def __init__(self, device, width: int, height: int, fps: int = 30,
                 stream_size: tuple[int, int] = D435_STREAM_SIZE, timeout_s: float = DEFAULT_TIMEOUT_S):
        if rs is None:
            raise CompservoError("the RealSense camera needs pyrealsense2: pip install -e '.[real]' "
                                 "(and apt-get install libusb-1.0-0)")
        if timeout_s <= 0:
            raise CompservoError(f"camera timeout must be positive, got {timeout_s} s")
        # A device found by serial lives only as long as its context.
        self._context = rs.context() if isinstance(device, str) else None
        self.device = _device_by_serial(self._context, device) if isinstance(device, str) else device
        self.name = _device_name(self.device)
        self.timeout_s = timeout_s
        self._opened: list = []
        self._started: list = []

        sensors = list(self.device.query_sensors())
        for sensor in sensors:
            try:
                if sensor.supports(rs.option.global_time_enabled):
                    sensor.set_option(rs.option.global_time_enabled, 1.0)   # frames stamped on the host's clock
            except RuntimeError:
                pass            # left as it is: read(captured_after=...) says so if the stamps are the camera's own
        colour_index, colour_profile = _find_stream(self.name, sensors, rs.stream.color, rs.format.rgb8,
                                                    stream_size, fps)
        depth_index, depth_profile = _find_stream(self.name, sensors, rs.stream.depth, rs.format.z16,
                                                  stream_size, fps)
        if not sensors[depth_index].is_depth_sensor():
            raise CameraError(f"{self.name}: the sensor streaming depth reports no depth scale")
        self.depth_scale = float(sensors[depth_index].as_depth_sensor().get_depth_scale())

        intrinsics = colour_profile.get_intrinsics()
        if any(c != 0.0 for c in intrinsics.coeffs):
            # CameraFrame is a pinhole camera; using a distorted image as one would bend every projection.
            raise CameraError(f"{self.name}: the colour stream has lens distortion {list(intrinsics.coeffs)} "
                              f"({_enum_name(intrinsics.model)}); only undistorted colour streams are supported")
        self.stream_K = np.array([[intrinsics.fx, 0.0, intrinsics.ppx],
                                  [0.0, intrinsics.fy, intrinsics.ppy],
                                  [0.0, 0.0, 1.0]])
        self.stream_size = (intrinsics.width, intrinsics.height)
        self.crop_resize = CropResize.centred(intrinsics.width, intrinsics.height, width, height)
        self.K = self.crop_resize.intrinsics(self.stream_K)

        self._align = rs.align(rs.stream.color)
        # A queue of one frameset: a read gets the newest frames, never a backlog of old ones.
        self._syncer = rs.syncer(1)
        # (colour number, colour ms, depth number, depth ms) of the last frame handed out: a new one must pass all four.
        self._last_stamps: tuple[int, float, int, float] | None = None
        profiles_by_sensor: dict[int, list] = {}
        for index, profile in ((colour_index, colour_profile), (depth_index, depth_profile)):
            profiles_by_sensor.setdefault(index, []).append(profile)
        try:
            for index, profiles in profiles_by_sensor.items():
                sensors[index].open(profiles)
                self._opened.append(sensors[index])
                sensors[index].start(self._syncer)
                self._started.append(sensors[index])
        except RuntimeError as e:
            self.close()
            raise CameraError(f"{self.name}: cannot start its colour and depth streams: {e}") from e

    @classmethod
    def for_robot(cls, robot: str | RobotSpec, device, **kwargs) -> RealSenseCamera:
        """The camera at the frame size of `robot`'s data (robots/data/ROBOT.yaml, camera width and height): the
        size its demonstration bank holds."""
        spec = load_robot_spec(robot) if isinstance(robot, str) else robot
        return cls(device, spec.camera.width, spec.camera.height, **kwargs)

    @property
    def size(self) -> tuple[int, int]:
        """(H, W) of the frames `read()` returns."""
        return self.crop_resize.height, self.crop_resize.width

    @staticmethod
    def now() -> float:
        """Seconds on the clock of `captured_at`: the host's system clock, which librealsense's global and
        system-time stamps are on."""
        return time.time()

    def read(self, timeout_s: float | None = None, captured_after: float | None = None) -> StampedFrame:
        """The next colour frame with its aligned depth; CameraError if none arrives in time or it is stale.

        `captured_after` (seconds on the `now()` clock): frames captured until then are skipped, and a frame whose
        capture time is unknown is a CameraError."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        lone_frame, skipped = None, None
        while (remaining_ms := int((deadline - time.monotonic()) * 1000)) > 0:
            arrived, frames = self._syncer.try_wait_for_frames(remaining_ms)
            if not arrived:
                break
            colour, depth = frames.get_color_frame(), frames.get_depth_frame()
            if colour and depth:
                captured_at = self._captured_at(colour)
                if captured_after is None:
                    return self._convert(frames, colour, depth, captured_at)
                if captured_at is None:
                    raise CameraError(f"{self.name}: frames are stamped on the camera's own clock "
                                      f"({_enum_name(colour.get_frame_timestamp_domain())}), which says nothing of "
                                      f"when they were captured on the host's; turn on global time")
                if captured_at > captured_after:
                    return self._convert(frames, colour, depth, captured_at)
                skipped = (colour.get_frame_number(), captured_after - captured_at)   # taken before: not this one
                continue
            # The syncer passes a frame on alone when it has no partner (always so for each stream's first frame);
            # half a frameset is no frame, so wait for the next one within the same deadline.
            lone_frame = colour or depth
        detail = ""
        if skipped:
            detail = f"; the last, #{skipped[0]}, was captured {skipped[1] * 1e3:.0f} ms before that"
        elif lone_frame:
            detail = (f"; only a {_enum_name(lone_frame.profile.stream_type())} frame "
                      f"#{lone_frame.get_frame_number()} came without its partner")
        what = "new colour+depth frame" if captured_after is None else \
            f"colour+depth frame captured after {captured_after:.3f} s"
        raise CameraError(f"{self.name}: no {what} within {timeout_s * 1e3:.0f} ms{detail} (is the camera streaming?)")

    @staticmethod
    def _captured_at(colour) -> float | None:
        """The frame's capture time on the `now()` clock, or None when its stamp is on the camera's own clock."""
        domain, t = colour.get_frame_timestamp_domain(), colour.get_timestamp() / 1e3
        if domain == rs.timestamp_domain.global_time:
            return t
        if domain == rs.timestamp_domain.system_time:
            return t - MAX_COLOUR_LATENCY_S       # when it arrived: captured up to the latency before
        return None

    def _convert(self, frames, colour, depth, captured_at: float | None) -> StampedFrame:
        stamps = (colour.get_frame_number(), colour.get_timestamp(), depth.get_frame_number(), depth.get_timestamp())
        if self._last_stamps is not None:
            names = ("colour frame number", "colour timestamp", "depth frame number", "depth timestamp")
            stuck = [name for name, new, old in zip(names, stamps, self._last_stamps) if new <= old]
            if stuck:
                last = self._last_stamps
                raise CameraError(f"{self.name}: stale frame: {', '.join(stuck)} did not advance (colour "
                                  f"#{stamps[0]} at {stamps[1]:.3f} ms, depth #{stamps[2]} at {stamps[3]:.3f} ms; "
                                  f"last colour #{last[0]} at {last[1]:.3f} ms, depth #{last[2]} at {last[3]:.3f} ms)")
        aligned = self._align.process(frames)
        rgb = np.asanyarray(aligned.get_color_frame().get_data())
        depth_units = np.asanyarray(aligned.get_depth_frame().get_data())
        width, height = self.stream_size
        if rgb.shape != (height, width, 3) or depth_units.shape != (height, width):
            raise CameraError(f"{self.name}: frames of {rgb.shape} and {depth_units.shape}, expected "
                              f"({height}, {width}, 3) colour and ({height}, {width}) depth")
        metres = (self.crop_resize.depth(depth_units).astype(np.float64) * self.depth_scale).astype(np.float32)
        frame = CameraFrame(self.crop_resize.colour(rgb), metres, self.K.copy())
        self._last_stamps = stamps
        return StampedFrame(frame, stamps[1] / 1e3, int(stamps[0]), captured_at)

    def close(self) -> None:
        """Stop and close the streams (again is harmless)."""
        while self._started:
            self._started.pop().stop()
        while self._opened:
            self._opened.pop().close()

    def __enter__(self) -> RealSenseCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _enum_name(value) -> str:
    return str(value).rsplit(".", 1)[-1]


def _device_name(device) -> str:
    name = device.get_info(rs.camera_info.name) if device.supports(rs.camera_info.name) else "RealSense device"
    if device.supports(rs.camera_info.serial_number):
        name += f" {device.get_info(rs.camera_info.serial_number)}"
    return name


def _device_by_serial(context, serial: str):
    devices = list(context.query_devices())
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices if d.supports(rs.camera_info.serial_number)]
    for device, device_serial in zip(devices, serials):
        if device_serial == serial:
            return device
    raise CameraError(f"no RealSense camera with serial {serial} is connected "
                      f"(connected: {', '.join(serials) or 'none'}; is it plugged into USB 3?)")


def _find_stream(device_name: str, sensors: list, stream, fmt, size: tuple[int, int], fps: int):
    """(sensor index, video stream profile) of the sensor that streams `stream` in this mode."""
    offered = []
    for index, sensor in enumerate(sensors):
        for profile in sensor.get_stream_profiles():
            if profile.stream_type() != stream or not profile.is_video_stream_profile():
                continue
            video = profile.as_video_stream_profile()
            if (video.format(), video.width(), video.height(), video.fps()) == (fmt, size[0], size[1], fps):
                return index, video
            offered.append(f"{video.width()}x{video.height()} {_enum_name(video.format())} @ {video.fps()}")
    raise CameraError(f"{device_name} has no {_enum_name(stream)} stream {size[0]}x{size[1]} {_enum_name(fmt)} "
                      f"@ {fps} fps; it offers: {', '.join(offered) or 'none'}")
