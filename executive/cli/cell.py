"""The robot verbs: `doctor`, `calibrate` (simulator or the real cell) and `teleop record` (demonstrations by hand)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from executive.cli.common import REAL_ROBOTS, add_robot, add_world, check_robot, check_task, checked_realism, emit, verb
from executive.evaluation.banks import default_bank_dir
from executive.evaluation.provenance import provenance
from robots.calibration import (DEFAULT_POSES, CharucoBoard, calibrate_hand_eye, calibration_file, check_pose_count,
                                write_calibration)
from robots.errors import CompservoError
from robots.real.cell import load_cell
from robots.real.drivers import connect_cell, doctor
from robots.sim.calibration_board import board_on_table, calibrate_in_sim
from robots.sim.profiles import bank_realism
from robots.sim.scene_config import TASKS
from robots.sim.scenes import DEMONSTRATION_RESET
from robots.sim.scripted_mouse import ScriptedSpaceMouse, sim_masker
from robots.sim.tasks import make_env
from robots.spacemouse import PySpaceMouse
from skills.memory import Bank
from skills.memory.bank import note_recording
from skills.memory.demo_file import validate_demo_file
from skills.teleop import TeleopRecorder, depth_masker


def register(sub) -> None:
    """Add this module's verbs to the `compservo` parser."""
    p = sub.add_parser("teleop", help="record demonstrations by hand with a 3D mouse (SpaceMouse)")
    tsub = p.add_subparsers(dest="teleop_verb", required=True)
    q = verb(tsub, "record", cmd_teleop,
             help="jog the TCP with the mouse, button 0 takes each keyframe; one demo per run",
             description="Drive the TCP with a SpaceMouse (pyspacemouse) and press button 0 at each keyframe, in the "
                         "order the scripted expert records them; the demo goes into the bank (default: the task's "
                         "default bank). In the simulator --scripted moves the mouse for you (the expert's "
                         "waypoints).")
    q.add_argument("task", help=f"task: {' or '.join(TASKS)}")
    add_robot(q, "ur3-real", real=True)
    q.add_argument("--out", default=None, help="bank folder (default: the task's default bank)")
    q.add_argument("--target", default=None, help="the shape the demonstration moves (default in the simulator: trapeze)")
    q.add_argument("--seed", type=int, default=0, help="simulated scene seed (default: 0)")
    q.add_argument("--scripted", action="store_true", help="simulator only: a scripted hand moves the mouse")
    add_world(q)

    p = verb(sub, "doctor", cmd_doctor,
             help="check a robot part by part (real cell: arm, gripper, camera, calibration)",
             description="Connect to the robot's parts one by one and say what works; the first that does not is one "
                         "line naming it, exit status 2.")
    add_robot(p, "ur3-real", real=True)

    p = verb(sub, "calibrate", cmd_calibrate,
             help="hand-eye calibration of the wrist camera from a ChArUco board (simulator or the real cell)",
             description="Clear the robot's simulated cell, put a ChArUco board on the table, move through POSES "
                         "views of it and fit the camera mount T_tcp_cam (and the intrinsics); print it with its "
                         "error against the simulator's true mount, and the nominal mount's error beside it.")
    add_robot(p, "ur3", real=True, note="; ur3-real: the real cell, with --host and --board-at")
    p.add_argument("--poses", type=int, default=DEFAULT_POSES, help=f"viewpoints (default: {DEFAULT_POSES})")
    p.add_argument("--board-at", default=None, metavar="X,Y[,YAW_DEG]",
                   help="ur3-real: where the ChArUco board lies in the base frame, to a few cm (default: the "
                        "workspace's object centre)")
    p.add_argument("--seed", type=int, default=0, help="scene and viewpoint seed (default: 0)")
    p.add_argument("--write", action="store_true",
                   help="write the result to $COMPSERVO_HOME/calibration/ROBOT.yaml (not the shipped robot data)")
    add_world(p)


def cmd_teleop(args) -> int:
    """Record demonstrations by hand with a 3D mouse (or, in the simulator, --scripted: the expert's hand)."""
    check_task(args.task)
    check_robot(args.robot, real=True)
    out = Path(args.out) if args.out else default_bank_dir(args.task, args.robot, checked_realism(args))
    bank = Bank(out)
    if args.robot in REAL_ROBOTS:
        if args.scripted:
            raise CompservoError("--scripted drives a simulated scene; on the real cell the SpaceMouse does")
        cell = load_cell(args.robot).with_host(args.host)
        robot, env = connect_cell(cell), None
        mouse, masker, name = PySpaceMouse(), depth_masker(min_range=0.195), cell.arm.name
    else:
        env = make_env(args.task, args.robot, realism=checked_realism(args), target_object=args.target or "trapeze")
        env.reset(seed=args.seed, options=dict(DEMONSTRATION_RESET))
        robot, name = env.robot, args.robot
        mouse = ScriptedSpaceMouse(env) if args.scripted else PySpaceMouse()
        masker = sim_masker(env)
    try:
        rec = TeleopRecorder(robot, args.task, mouse, masker, name, env.truth.target if env else args.target or "",
                             args.seed)
        if not rec.target:
            raise CompservoError("on the real cell say which shape the demonstration moves: --target SHAPE")
        print(f"teleop: jog with the mouse, press button 0 at each keyframe: "
              f"{', '.join(k[0] for k in rec.sequence)}", file=sys.stderr)
        demo = rec.record(on_keyframe=lambda n: print(f"  keyframe {n}", file=sys.stderr))
        demo_id = bank.add(demo)
        note_recording(bank, robot.spec, bank_realism(env.profile) if env is not None else None, 1, 1)
    finally:
        if env is not None:
            env.close()
        else:
            robot.close()
    try:
        validate_demo_file(bank.path(demo_id))
    except CompservoError as e:
        raise CompservoError(f"the recorded demo does not validate: {e}") from None
    payload = {"bank": str(out), "demo": demo_id, "frames": len(demo.tcp_poses), "keyframes": len(demo.keyframes)}
    emit(args, payload, [f"recorded {demo_id} ({len(demo.tcp_poses)} frames, {len(demo.keyframes)} keyframes) "
                          f"into {out}"])
    return 0


def cmd_doctor(args) -> int:
    """Check a robot part by part and say what is wrong."""
    if check_robot(args.robot, real=True) in REAL_ROBOTS:
        lines = doctor(load_cell(args.robot).with_host(args.host))
    else:
        env = make_env("shape_sort", args.robot)
        try:
            env.reset(seed=0)
            frame = env.robot.observe()
            lines = [f"sim: the {args.robot} in the {env.profile.name} world, camera "
                     f"{frame.rgb.shape[1]}x{frame.rgb.shape[0]}, gripper opening {frame.gripper_opening * 1e3:.1f} mm"]
        finally:
            env.close()
        mount = calibration_file(args.robot)
        lines.append(f"calibration: {mount}" if mount.exists() else "calibration: none written (the nominal mount)")
    emit(args, {"robot": args.robot, "checks": lines}, lines)
    return 0


def _calibrate_cell(args) -> int:
    """calibrate --robot ur3-real: the board lies where --board-at says (to a few cm); the fit is written with --write."""
    check_pose_count(args.poses)
    cell = load_cell(args.robot).with_host(args.host)
    board = CharucoBoard()
    x, y, *yaw = (float(v) for v in (args.board_at or ",".join(map(str, cell.arm.object_center))).split(","))
    robot = connect_cell(cell)
    try:
        robot.go_home()
        result = calibrate_hand_eye(robot, board, board_on_table(board, (x, y), np.deg2rad(yaw[0]) if yaw else 0.0),
                                    args.poses, args.seed)
        robot.go_home()
    finally:
        robot.close()
    found = result.to_json()
    lines = [f"hand-eye calibration of the {args.robot} at {cell.host}: {result.views_usable} of "
             f"{result.views_planned} views usable, reprojection rms {result.reprojection_rms_px:.3f} px",
             f"  T_tcp_cam: xyz {np.round(np.asarray(found['xyz']) * 1e3, 3).tolist()} mm, rpy "
             f"{np.round(np.rad2deg(found['rpy']), 4).tolist()} deg"]
    payload = {"robot": args.robot, "host": cell.host, "calibration": found}
    if args.write:
        payload["written"] = str(write_calibration(result, args.robot, about={"world": f"real cell {cell.host}"}))
        lines.append(f"wrote {payload['written']} (the cell reads it from now on)")
    emit(args, payload, lines)
    return 0


def cmd_calibrate(args) -> int:
    if check_robot(args.robot, real=True) in REAL_ROBOTS:
        return _calibrate_cell(args)
    check_pose_count(args.poses)
    result, scores = calibrate_in_sim(args.robot, checked_realism(args), args.seed, args.poses)
    found = result.to_json()
    payload = {"robot": args.robot, "realism": args.realism, "seed": args.seed, **provenance(), "calibration": found,
               **scores}
    xyz_mm = np.asarray(found["xyz"]) * 1e3
    rpy_deg = np.rad2deg(Rotation.from_matrix(result.T_tcp_cam[:3, :3]).as_euler("xyz"))
    k = found["intrinsics"]
    lines = [f"hand-eye calibration of the {args.robot} ({args.realism} world, seed {args.seed}): "
             f"{result.views_usable} of {result.views_planned} views usable ({result.views_reached} reachable), "
             f"reprojection rms {result.reprojection_rms_px:.3f} px",
             f"  T_tcp_cam: xyz {np.round(xyz_mm, 3).tolist()} mm, rpy {np.round(rpy_deg, 4).tolist()} deg; "
             f"K fx {k['fx']:.2f} fy {k['fy']:.2f} cx {k['cx']:.2f} cy {k['cy']:.2f}",
             f"  against the simulator's true mount: {scores['position_error_mm']:.3f} mm, "
             f"{scores['rotation_error_deg']:.3f} deg (the nominal mount: "
             f"{scores['nominal_position_error_mm']:.3f} mm, {scores['nominal_rotation_error_deg']:.3f} deg)"]
    if args.write:
        path = write_calibration(result, args.robot, about={"world": f"simulator, realism {args.realism}",
                                                            "seed": args.seed, "commit": payload["commit"]})
        payload["written"] = str(path)
        lines.append(f"wrote {path}")
    emit(args, payload, lines)
    return 0
