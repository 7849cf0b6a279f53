"""The page's server without a browser: it listens on 127.0.0.1 only, a port in use is one error naming it, the
event stream sends the present state to every (re)connecting client and what changes after, the run's end is
announced and the server keeps serving; and the files of the page are package data."""
from __future__ import annotations

import json
import socket
import tomllib
import urllib.request
from pathlib import Path

import pytest
from py_trees.common import Status

from executive.trees import load_tree
from executive.watch import Watch
from executive.watch.page_data import plan_payload, tree_payload
from executive.watch.uids import build_layout
from executive.watch.view_server import STATIC, ViewServer
from robots.errors import CompservoError

REPO = Path(__file__).resolve().parents[2]


def _events(url: str, until: str) -> list[tuple[str, dict]]:
    """The events of a fresh connection to the stream, up to the first of kind `until`."""
    out, kind = [], None
    with urllib.request.urlopen(url + "events", timeout=10) as r:
        while not out or out[-1][0] != until:
            line = r.readline().decode().rstrip("\n")
            if line.startswith("event: "):
                kind = line[7:]
            elif line.startswith("data: "):
                out.append((kind, json.loads(line[6:])))
    return out


def test_the_stream_gives_each_client_the_present_and_survives_the_end():
    view = ViewServer(0)
    try:
        assert view.host == "127.0.0.1" and view._http.server_address[0] == "127.0.0.1"
        root = load_tree("shape_sort")
        watch = Watch("shape_sort", root, [view])
        watch.start(0.0)
        first = dict(_events(view.url, "status"))
        assert {"tree", "mode", "status"} <= set(first)
        assert [n["label"][0] for n in first["tree"]["nodes"]][:2] == ["→ steps", "PlanPath"]
        assert first["status"]["shown"] == [0] * 6
        root.status = Status.RUNNING
        root.children[0].status = Status.SUCCESS
        watch.after_tick(1, 0.0)
        watch.close(0.05)
        again = dict(_events(view.url, "end"))             # a reconnect: the latest of each kind
        assert again["status"]["shown"][:3] == [1, 1, 2] and again["end"]["tick"] == 1
        page = urllib.request.urlopen(view.url, timeout=5).read().decode()
        assert "<svg" in page and "view.js" in page
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(view.url + "image.png", timeout=5)   # no image without a robot
    finally:
        view.shutdown()


def test_a_port_in_use_is_one_error_naming_it():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(CompservoError, match=f"port {port} on 127.0.0.1 is in use"):
            ViewServer(port)


def test_the_page_draws_every_node_as_the_renderer_places_them():
    from executive.render import node_label, place_tree
    root = load_tree("sort_all")
    drawn = tree_payload(build_layout("sort_all", root))
    pos, columns = place_tree(root, lambda n: n.children)
    behaviours = [b for b in root.iterate()]
    want = sorted((pos[id(b)], node_label(type(b), b.name)[0]) for b in behaviours)
    got = sorted(((n["x"], n["depth"]), "\n".join(n["label"])) for n in drawn["nodes"])
    assert got == want and drawn["columns"] == columns


def test_the_plan_panel_shows_the_latest_plan_and_every_part():
    events = [{"tick": 0, "event": "plan", "why": "initial", "cost": 1.5, "goal_score": 0.5,
               "parts": [{"demo_id": "demo_0001", "part": 0, "skills": ["locate"], "score_in": 0.9}]},
              {"tick": 12, "event": "part_done", "part": "demo_0001/0", "skills": ["locate"]}]
    p = plan_payload(events)
    assert p["plan"]["parts"] == ["demo_0001/0 [locate]"] and p["plan"]["scores"] == [0.9]
    assert p["parts"] == [{"tick": 12, "part": "demo_0001/0", "done": True, "reason": "", "skills": ["locate"]}]


def test_the_page_files_are_package_data():
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["executive"]
    shipped = {str(p.relative_to(REPO / "executive")) for p in [*STATIC.iterdir(),
                                                               REPO / "executive/watch/btcpp_builtin_models.xml"]}
    import fnmatch
    assert all(any(fnmatch.fnmatch(f, pat) for pat in data) for f in shipped), (shipped, data)


def test_a_replay_reads_a_log_with_its_result_beside_it_or_the_result_alone(tmp_path):
    import shutil
    from executive.watch.page_data import replay_payload
    example = REPO / "docs" / "examples" / "shape_sort_seed1000.btlog"
    result = json.loads(example.with_suffix(".json").read_text())
    both = replay_payload(example)
    assert len(both["frames"]) == result["ticks"] and both["per_tick"]
    assert len(both["timeline"]) == len(result["plans"]) + len(result["parts"])
    assert both["result"]["success"] == result["success"]
    shutil.copy(example.with_suffix(".json"), tmp_path / "alone.json")
    alone = replay_payload(tmp_path / "alone.json")            # no statuses: the tree, the plans and parts only
    assert len(alone["frames"]) == result["ticks"] and not any(f[1] for f in alone["frames"])
    assert alone["timeline"] == both["timeline"] and alone["tree"]["nodes"] == both["tree"]["nodes"]
    (tmp_path / "other.json").write_text('{"points": []}')
    with pytest.raises(CompservoError, match="not an episode result"):
        replay_payload(tmp_path / "other.json")
