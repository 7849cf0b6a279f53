"""What every verb of the `compservo` command shares: output (one JSON object with --json), progress bars, the
checked --realism, --robot, --task and --objects values, and the arguments several verbs take."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import py_trees
from tqdm import tqdm

from robots.atomic import write_text_atomic
from robots.errors import CompservoError
from robots.sim.profiles import DEFAULT_PROFILE, PROFILES, load_profile
from robots.sim.scene_config import TASKS, SceneConfig


ROBOTS = ("iiwa", "ur3")
REAL_ROBOTS = ("ur3-real",)


def emit(args, payload: dict, lines: list[str]) -> None:
    """The verb's result: `payload` as one JSON line with --json, else `lines` for a person."""
    if args.json:
        print(json.dumps(payload, default=_jsonable))
    else:
        print("\n".join(lines))


def _jsonable(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_rows(path: str | None, summary: dict, rows: list, name: str) -> None:
    """A per-trial / per-query file (when `path` is given): the rows with the commit and world of the run that
    produced them."""
    if path:
        keys = ("commit", "dirty", "robot", "realism", "seed", "similarity")
        write_text_atomic(Path(path), json.dumps({**{k: summary[k] for k in keys if k in summary}, name: rows},
                                                 indent=1))


def progress(total: int, desc: str, unit: str = "demo"):
    """A progress bar on stderr (off when stderr is not a terminal)."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=None)


def checked_realism(args) -> str:
    """The --realism value, checked (a bad name, file, key or value is one line and exit 2); a profile file as an
    absolute path, so that sweep workers started elsewhere find it."""
    load_profile(args.realism)
    return args.realism if args.realism in PROFILES else str(Path(args.realism).expanduser().resolve())


def check_robot(name: str, real: bool = False) -> str:
    """A simulated robot's name (`real`: or the real cell's), else a user error listing the choices."""
    known = ROBOTS + (REAL_ROBOTS if real else ())
    if name not in known:
        raise CompservoError(f"unknown robot '{name}'; choose one of: {', '.join(known)}")
    return name


def check_task(name: str | None) -> str | None:
    if name is not None and name not in TASKS:
        raise CompservoError(f"unknown task '{name}'; choose one of: {', '.join(TASKS)}")
    return name


def scene_kwargs(args) -> dict:
    kw = {"yaw_range": SceneConfig.named_yaw_range(args.yaw_range), "realism": checked_realism(args)}
    if args.target:
        kw["target_object"] = args.target
    return kw


def objects_scene(objects: str | None) -> dict:
    """--objects A,B[,C]: those shapes on the table, every one of them a target (the task is done when all are)."""
    if not objects:
        return {}
    names = tuple(o.strip() for o in objects.split(",") if o.strip())
    scene = {"objects": names, "target_object": "all"}
    SceneConfig(**scene)          # unknown or repeated shapes: a user error before anything is built
    return scene


def csv_list(text: str, cast=str) -> list:
    try:
        return [cast(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CompservoError(f"cannot read the list '{text}'") from None


def tree_printer():
    """A tick callback printing the tree with statuses to stderr whenever the display changes."""
    last = [""]

    def show(root, tick):
        text = py_trees.display.unicode_tree(root, show_status=True)
        if text != last[0]:
            print(f"--- tick {tick}\n{text}", file=sys.stderr)
            last[0] = text
    return show


def verb(sub, name: str, func, json_help: str = "print one JSON object as the last line of stdout", **parser):
    """A verb's parser (`parser`: its help and description), the function that runs it, and --json."""
    p = sub.add_parser(name, **parser)
    p.set_defaults(func=func)
    add_json(p, json_help)
    return p


def add_json(p, json_help="print one JSON object as the last line of stdout"):
    p.add_argument("--json", action="store_true", help=json_help)


def add_robot(p, default: str = "iiwa", real: bool = False, note: str = "") -> None:
    """--robot: a simulated robot (`real`: or the real cell, which then takes --host)."""
    names = ROBOTS + (REAL_ROBOTS if real else ())
    p.add_argument("--robot", default=default, help=f"robot: {', '.join(names)} (default: {default}{note})")
    if real:
        p.add_argument("--host", default=None,
                       help="the real cell's UR controller (default: robots/data/ur3_real.yaml)")


def add_world(p):
    p.add_argument("--realism", default=DEFAULT_PROFILE, metavar="PROFILE",
                   help=f"how imperfect the simulated cell is: {', '.join(PROFILES)} or a profile .yaml file "
                        f"(default: {DEFAULT_PROFILE}; see `compservo realism show NAME`)")


def add_search(p):
    from skills.servoing.alignment import SEARCH_MODES, AlignmentConfig

    p.add_argument("--search", default=AlignmentConfig.search, choices=SEARCH_MODES,
                   help="the alignment's prior search: exhaustive (each frame afresh) or tracking (each frame from "
                        f"the last fit and the arm's motion; see docs/REALISM.md) (default: {AlignmentConfig.search})")


def add_scene(p):
    p.add_argument("task", help=f"task scene: {' or '.join(TASKS)}")
    add_robot(p)
    p.add_argument("--seed", type=int, default=0, help="first scene seed (default: 0)")
    p.add_argument("--yaw-range", default="hard", choices=("easy", "hard"),
                   help="object yaw range: easy = +-pi/6, hard = +-pi/2 (default: hard)")
    p.add_argument("--target", default=None, help="target shape: trapeze, oval, semicircle or random "
                                                  "(default: trapeze)")
    add_world(p)
