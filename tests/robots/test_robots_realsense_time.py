"""When a RealSense frame was captured (robots/real/realsense.py, `captured_at`, `read(captured_after=...)`), on
librealsense's software_device of tests/robots/test_robots_realsense.py: frames captured before the time asked for are
skipped, however their stamp says when they were taken."""

from __future__ import annotations

import threading

import pytest

import test_robots_realsense as d435      # its software D435 and simulator views (skips where pyrealsense2 is missing)
from robots.errors import CameraError
from robots.real.realsense import MAX_COLOUR_LATENCY_S

rs = d435.rs
sim = d435.sim                            # the module's fixture: the simulator's views fed to the device
SoftwareD435, SimViews, FRAME_MS, _open, _first_frame = (d435.SoftwareD435, d435.SimViews, d435.FRAME_MS, d435._open,
                                                         d435._first_frame)


GLOBAL, SYSTEM = rs.timestamp_domain.global_time, rs.timestamp_domain.system_time


def _feed_later(device: SoftwareD435, sim: SimViews, frame_number: int, timestamp_ms: float, domain, delay_s=0.1):
    """Feed one frame from another thread `delay_s` from now, while the test's read waits."""
    timer = threading.Timer(delay_s, device.feed, (sim.rgb, sim.depth, frame_number, timestamp_ms, domain))
    timer.start()
    return timer


def test_frames_captured_before_the_time_asked_for_are_skipped(sim):
    """Global time: librealsense's stamp is the capture time on the host's clock. A read asked for a frame captured
    after t skips the one waiting in the queue (captured before t) and returns the next."""
    device = SoftwareD435()
    with _open(device) as camera:
        t = camera.now()
        old_ms = (t - 0.1) * 1e3
        device.feed(sim.rgb, sim.depth, 0, old_ms - FRAME_MS, GLOBAL)
        device.feed(sim.rgb, sim.depth, 1, old_ms, GLOBAL)              # waiting in the queue, captured before t
        timer = _feed_later(device, sim, 2, t * 1e3 + 5.0, GLOBAL)
        stamped = camera.read(captured_after=t)
        timer.join()
        assert stamped.frame_number == 2 and stamped.captured_at == pytest.approx(t + 0.005, abs=1e-6)
        # Without a newer frame in time, the read says which frame it skipped and by how much.
        device.feed(sim.rgb, sim.depth, 3, t * 1e3 + 5.0 + FRAME_MS, GLOBAL)
        with pytest.raises(CameraError, match=r"no colour\+depth frame captured after .* the last, #3, was captured "
                                              r"962 ms before that"):
            camera.read(captured_after=t + 1.0)


def test_a_frame_read_without_a_time_is_the_one_in_the_queue_however_old(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        old_ms = (camera.now() - 0.1) * 1e3
        device.feed(sim.rgb, sim.depth, 0, old_ms - FRAME_MS, GLOBAL)
        device.feed(sim.rgb, sim.depth, 1, old_ms, GLOBAL)
        stamped = camera.read()
        assert stamped.frame_number == 1 and stamped.captured_at == pytest.approx(old_ms / 1e3)


def test_an_arrival_stamp_counts_as_captured_the_largest_latency_earlier(sim):
    """System time (no frame metadata): the stamp is when the frame reached the host, so it may have been captured
    up to the colour stream's latency before; 100 ms after t is not late enough, 200 ms is."""
    device = SoftwareD435()
    with _open(device) as camera:
        t = camera.now()
        device.feed(sim.rgb, sim.depth, 0, t * 1e3 + 100.0 - FRAME_MS, SYSTEM)
        device.feed(sim.rgb, sim.depth, 1, t * 1e3 + 100.0, SYSTEM)
        timer = _feed_later(device, sim, 2, t * 1e3 + 200.0, SYSTEM)
        stamped = camera.read(captured_after=t)
        timer.join()
        assert stamped.frame_number == 2 and stamped.captured_at == pytest.approx(t + 0.2 - MAX_COLOUR_LATENCY_S)


def test_a_camera_clock_stamp_cannot_say_whether_a_frame_is_after_a_time(sim):
    device = SoftwareD435()
    with _open(device) as camera:
        assert _first_frame(device, camera, sim).captured_at is None
        device.feed(sim.rgb, sim.depth, 2)
        with pytest.raises(CameraError, match="stamped on the camera's own clock \\(hardware_clock\\)"):
            camera.read(captured_after=camera.now())
