"""What the browser page shows, as JSON-ready data: the tree drawn as executive/render.py draws it (same places,
same labels and fills), the current plan with its parts and costs, blackboard entries, and a replay's timeline.

A replay comes from a .btlog (ours or BT.CPP's) and/or an episode's result JSON beside it (same stem): the log gives
the statuses tick by tick, the JSON the plans and parts (its ticks are robot time: tick k ran at k control periods),
and FILE.images/ beside the log the wrist images the run kept (run --btlog-images).
"""
from __future__ import annotations

import json
from pathlib import Path

import py_trees

from executive.nodes.registry import BTCPP, NODES
from executive.render import node_label, place_tree
from executive.watch.btlog import images_dir, read_btlog
from executive.watch.uids import TreeLayout, layout_from_xml
from robots.errors import CompservoError
from robots.protocol import CONTROL_PERIOD_S

# A node type this executive does not have (a BT.CPP log of another tree) is drawn by its model's category.
_CATEGORY = {"Control": py_trees.composites.Composite, "Decorator": py_trees.decorators.Decorator}


def _categories(xml: str) -> dict[str, str]:
    import xml.etree.ElementTree as ET
    models = ET.fromstring(xml).find("TreeNodesModel")
    return {} if models is None else {m.attrib.get("ID", ""): m.tag for m in models}


def tree_payload(layout: TreeLayout, title: str = "") -> dict:
    """The drawn tree: one box per node the renderer draws (SubTree calls are expanded in place, as in py_trees),
    each with its uid, place, label and fill; edges by uid."""
    categories = _categories(layout.xml)
    by_uid = {n.uid: n for n in layout.nodes}

    def drawn_parent(n):
        p = n.parent
        while p is not None and by_uid[p].registration == "SubTree":
            p = by_uid[p].parent
        return p

    drawn = [n for n in layout.nodes if n.registration != "SubTree"]
    kids: dict[int | None, list] = {}
    for n in drawn:
        kids.setdefault(drawn_parent(n), []).append(n)
    if not kids.get(None):
        raise CompservoError("the tree has no node to draw")
    root = kids[None][0]
    pos, columns = place_tree(root, lambda n: kids.get(n.uid, []))
    boxes = []
    for n in drawn:
        cls = NODES.get(n.registration) or BTCPP.get(n.registration) or \
            type(n.registration, (_CATEGORY.get(categories.get(n.registration), py_trees.behaviour.Behaviour),), {})
        text, fill = node_label(cls, n.name)
        x, depth = pos[id(n)]
        boxes.append({"uid": n.uid, "x": x, "depth": depth, "label": text.split("\n"), "fill": fill,
                      "path": n.full_path, "parent": drawn_parent(n)})
    # A SubTree node shows its tree's root status: the page colours the root's box, so that status is enough.
    return {"title": title, "columns": columns, "depth": 1 + max(b["depth"] for b in boxes), "nodes": boxes,
            "instances": [p for _, p in layout.instances]}


def plan_payload(events: list[dict]) -> dict:
    """The latest plan (parts, per-edge scores, cost, why, tick) and every part outcome so far."""
    plans = [e for e in events if e["event"] in ("plan", "replan")]
    parts = [{"tick": e["tick"], "part": e.get("part"), "done": e["event"] == "part_done",
              "reason": e.get("reason", ""), "skills": e.get("skills", [])}
             for e in events if e["event"] in ("part_done", "part_failed")]
    plan = None
    if plans:
        p = plans[-1]
        plan = {"tick": p["tick"], "why": p.get("why", ""), "cost": p.get("cost"),
                "parts": [f"{q['demo_id']}/{q['part']}" + (f" [{'+'.join(q['skills'])}]" if q.get("skills") else "")
                          for q in p.get("parts", [])],
                "scores": [q.get("score_in") for q in p.get("parts", [])], "goal_score": p.get("goal_score")}
    return {"plan": plan, "plans": len(plans), "parts": parts}


def describe(value) -> str:
    """A blackboard value for a person: scalars as they are, a plan by its parts, anything else by its type."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return repr(value) if isinstance(value, str) else str(value)
    plan = getattr(value, "plan", None)
    if plan is not None and hasattr(value, "layer") and hasattr(plan, "nodes"):
        return f"{type(value).__name__}: layer {value.layer}, " + " -> ".join(n.key for n in plan.nodes)
    return f"<{type(value).__name__}>"


def _find(path: Path, suffix: str) -> Path | None:
    other = path.with_suffix(suffix)
    return other if other.exists() else None


def _frames(transitions: list[tuple[int, int, int]], ticks: int | None) -> list[list]:
    """[t_us, [[uid, status], ...]] per frame: one per tick when the log is on the control period's grid (ours,
    robot time), else one per distinct timestamp (BT.CPP's, wall time)."""
    period = round(CONTROL_PERIOD_S * 1e6)
    if transitions and all(abs(t - round(t / period) * period) <= 1 for t, _, _ in transitions):
        last = max(round(transitions[-1][0] / period), (ticks or 0) - 1)
        frames = [[k * period, []] for k in range(last + 1)]
        for t, uid, status in transitions:
            frames[round(t / period)][1].append([uid, status])
        return frames
    frames = []
    for t, uid, status in transitions:
        if not frames or frames[-1][0] != t:
            frames.append([t, []])
        frames[-1][1].append([uid, status])
    return frames


def replay_payload(path: str | Path) -> dict:
    """A replay from a .btlog or an episode's result JSON (each finds the other beside it, same stem)."""
    path = Path(path)
    if not path.exists():
        raise CompservoError(f"{path}: no such file")
    if path.suffix == ".btlog":
        log_path, json_path = path, _find(path, ".json")
    elif path.suffix == ".json":
        log_path, json_path = _find(path, ".btlog"), path
    else:
        raise CompservoError(f"{path}: view replays a .btlog or an episode's .json (with its events)")
    result = None
    if json_path is not None:
        try:
            result = json.loads(json_path.read_text())
        except json.JSONDecodeError as e:
            raise CompservoError(f"{json_path}: not JSON ({e.msg} at byte {e.pos})") from None
        if not isinstance(result, dict) or "plans" not in result:
            raise CompservoError(f"{json_path}: not an episode result (no plans; write one with run --json)")
    frames, tree, images = [], None, []
    if log_path is not None:
        folder = images_dir(log_path)
        images = sorted([int(f.stem), f.name] for f in folder.glob("*.jpg") if f.stem.isdigit()) \
            if folder.is_dir() else []
        log = read_btlog(log_path)
        layout = layout_from_xml(log.xml)
        tree = tree_payload(layout, str(log_path.name))
        frames = _frames(log.transitions, result.get("ticks") if result else None)
    elif result is not None:
        from executive.watch.uids import build_layout
        tree = tree_payload(build_layout(result["tree"]), Path(result["tree"]).name)
        frames = [[round(t * CONTROL_PERIOD_S * 1e6), []] for t in range(result.get("ticks", 0))]
    events = []
    if result is not None:
        events = [{**e, "event": e.get("event", "plan")} for e in result.get("plans", [])] + result.get("parts", [])
        events.sort(key=lambda e: e["tick"])
    timeline = [{"t_us": round(e["tick"] * CONTROL_PERIOD_S * 1e6), "tick": e["tick"],
                 **plan_payload(events[:i + 1])} for i, e in enumerate(events)]
    period = round(CONTROL_PERIOD_S * 1e6)
    per_tick = all(f[0] == k * period for k, f in enumerate(frames))       # frame k is tick k + 1
    return {"tree": tree, "frames": frames, "timeline": timeline, "per_tick": per_tick, "images": images,
            "source": str(path), "result": None if result is None else
            {k: result.get(k) for k in ("success", "failure_reason", "ticks", "seed", "task", "robot")}}
