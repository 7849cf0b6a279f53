"""Connecting to the real cell: the UR controller over RTDE, the Robotiq gripper, the RealSense, and `doctor`.

Each connection fails in one line naming the device, its address and what went wrong, within the data file's
time-out: ur-rtde gives up at once on a refused connection, and the gripper and camera have their own time-outs.
"""
from __future__ import annotations

import time

from robots.errors import CompservoError
from robots.native import native_output_silenced
from robots.calibration import calibration_file
from robots.real.cell import RealCellSpec

GRIPPER_ACTIVATION_S = 10.0     # a 2F-85 activating from reset opens and closes fully first: a few seconds


def connect_arm(cell: RealCellSpec):
    """(control, receive): ur-rtde's RTDEControlInterface and RTDEReceiveInterface on the cell's controller."""
    try:
        import rtde_control
        import rtde_receive
    except ImportError:
        raise CompservoError("the real UR arm needs ur-rtde: pip install -e '.[real]'") from None
    try:
        # ur-rtde logs a refused connection to stderr itself; the one-line error below says it.
        with native_output_silenced():
            receive = rtde_receive.RTDEReceiveInterface(cell.host, cell.rtde_frequency_hz)
            control = rtde_control.RTDEControlInterface(cell.host, cell.rtde_frequency_hz)
    except RuntimeError as e:
        raise CompservoError(f"UR controller at {cell.host}: {str(e).strip()}") from None
    return control, receive


def connect_cell(cell: RealCellSpec):
    """The cell's URRobot: arm, Robotiq gripper and wrist RealSense, all connected."""
    from robots.real.arm import URRobot
    from robots.real.realsense import RealSenseCamera
    from robots.real.robotiq import RobotiqGripper
    control, receive = connect_arm(cell)
    gripper = RobotiqGripper(cell.host, cell.gripper_port, timeout_s=cell.connect_timeout_s)
    gripper.connect(activation_timeout_s=GRIPPER_ACTIVATION_S)
    camera = RealSenseCamera.for_robot(cell.arm, cell.camera_serial or _only_camera(), fps=cell.camera_fps)
    return URRobot(cell, control, receive, camera, gripper)


def _only_camera() -> str:
    import pyrealsense2 as rs
    devices = list(rs.context().query_devices())
    if len(devices) != 1:
        raise CompservoError(f"RealSense: {len(devices)} cameras connected; give the serial in robots/data/"
                             f"ur3_real.yaml (camera.serial)")
    return devices[0].get_info(rs.camera_info.serial_number)


def doctor(cell: RealCellSpec) -> list[str]:
    """Check the cell part by part: one line per part that works; the first that does not is a CompservoError."""
    lines = []
    t0 = time.monotonic()
    control, receive = connect_arm(cell)
    lines.append(f"arm: UR controller at {cell.host} answers over RTDE ({time.monotonic() - t0:.2f} s)")
    if receive.isProtectiveStopped() or receive.isEmergencyStopped():
        raise CompservoError(f"arm: the UR controller at {cell.host} is in a protective or emergency stop")
    from robots.real.robotiq import RobotiqGripper
    gripper = RobotiqGripper(cell.host, cell.gripper_port, timeout_s=cell.connect_timeout_s)
    gripper.connect(activation_timeout_s=GRIPPER_ACTIVATION_S)
    lines.append(f"gripper: Robotiq on {cell.host}:{cell.gripper_port}, opening {gripper.opening_m() * 1e3:.1f} mm")
    gripper.close()
    from robots.real.realsense import RealSenseCamera
    with RealSenseCamera.for_robot(cell.arm, cell.camera_serial or _only_camera(), fps=cell.camera_fps) as cam:
        frame = cam.read().frame
        lines.append(f"camera: {cam.name}, {frame.size[1]}x{frame.size[0]} frames")
    mount = calibration_file(cell.name)
    lines.append(f"calibration: {mount}" if mount.exists() else
                 f"calibration: none written (the nominal mount of robots/data/{cell.arm.name}.yaml; run "
                 f"compservo calibrate --robot {cell.name} --host {cell.host} --write)")
    for iface in (control, receive):
        iface.disconnect()
    return lines
