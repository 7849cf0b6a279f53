"""Helpers for the watch tests: BehaviorTree.CPP's own Groot2 publisher and log reader (shared/tools/btcpp-groot-ref),
found beside the checkout or by $BTCPP_GROOT_REF, with the reason when they cannot run here."""
from __future__ import annotations

import ctypes.util
import importlib.util
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TOOLS = Path(os.environ.get("BTCPP_GROOT_REF", REPO.parent / "shared" / "tools" / "btcpp-groot-ref"))
REF = TOOLS / "btcpp_groot_ref"
PROBE = TOOLS / "groot2_probe.py"
READER = TOOLS / "btlog_read.py"
MODELS = REPO / "trees" / "models" / "compservo_nodes.xml"
SHIPPED = sorted((REPO / "trees").glob("*.xml"))


def missing() -> str:
    """Why the reference cannot run on this machine ('' when it can)."""
    if not REF.exists():
        return f"btcpp_groot_ref not found at {REF} (set BTCPP_GROOT_REF to the btcpp-groot-ref folder)"
    if ctypes.util.find_library("zmq") is None:
        return "libzmq5 is not installed (apt-get install -y libzmq5): btcpp_groot_ref needs libzmq.so.5"
    for mod in ("zmq", "msgpack"):
        if importlib.util.find_spec(mod) is None:
            return f"the Python package {mod} is missing (pip install '.[test]')"
    return ""


def probe(port: int, polls: int = 1, period_ms: int = 20, blackboard: str = "", xml_out: Path | None = None) -> dict:
    cmd = [sys.executable, str(PROBE), "--port", str(port), "--polls", str(polls), "--period-ms", str(period_ms)]
    cmd += ["--blackboard", blackboard] if blackboard else []
    cmd += ["--xml-out", str(xml_out)] if xml_out else []
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def read_btlog_with_tool(path: Path, xml_out: Path | None = None) -> dict:
    cmd = [sys.executable, str(READER), str(path)] + (["--xml", str(xml_out)] if xml_out else [])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def uid_rows(tsv: Path) -> list[tuple[int, str, str, str]]:
    rows = [line.split("\t") for line in tsv.read_text().splitlines()[1:]]
    return [(int(u), reg, name, path) for u, reg, name, path in rows]


def canonical(elem: ET.Element, unordered: bool = False):
    """An XML element up to attribute order and whitespace. A node model's ports are compared as a set: BT.CPP
    writes them in the order of its unordered_map (hash order), which names no order of their own."""
    kids = [canonical(c, elem.tag == "TreeNodesModel") for c in elem]
    if unordered:
        kids.sort()
    return elem.tag, tuple(sorted(elem.attrib.items())), (elem.text or "").strip(), tuple(kids)


def same_xml(a: str | bytes, b: str | bytes) -> bool:
    return canonical(ET.fromstring(a)) == canonical(ET.fromstring(b))
