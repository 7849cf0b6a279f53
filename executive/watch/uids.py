"""A tree as BehaviorTree.CPP 4.10 numbers and writes it, for Groot2 and the .btlog header.

BT.CPP gives every node a UID, 1, 2, ... in creation order: pre-order over the main tree, a `<SubTree>` node
numbered and then its tree expanded in place. Each node has a full path: the subtree instance's path, `/`, its name
(the main tree's nodes have their name alone). `WriteTreeToXML(tree, true, true)` writes one `<BehaviorTree>` per
subtree instance (with `_fullpath`), every node with `_uid` and its ports (an input port not given gets its
non-empty default), then the models of every registered node, built-ins included, sorted by ID.

py_trees' parser expands a SubTree in place without a node of its own, so the py_trees nodes are the BT.CPP nodes
minus the SubTree nodes, in the same pre-order; a SubTree's status is that of its tree's root (BT.CPP's SubTree
node is a decorator that returns its child's status).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import py_trees

from executive.models import models_xml
from executive.nodes.registry import NODES
from executive.trees import TreeError, main_tree, normalised_document, resolve_tree_path

BUILTIN_MODELS = Path(__file__).with_name("btcpp_builtin_models.xml")


@dataclass
class BtNode:
    uid: int
    registration: str                 # the XML tag (BT.CPP's registration ID), "SubTree" for a call
    name: str
    full_path: str
    subtree: str                      # full path of the subtree instance the node is in ("" for the main tree)
    behaviour: py_trees.behaviour.Behaviour | None = None   # None for a SubTree node
    child: int | None = None          # a SubTree node's tree root, by uid
    parent: int | None = None         # the uid of the node above (a SubTree node above a tree's root)


@dataclass
class TreeLayout:
    """The BT.CPP view of one loaded tree: nodes by uid (pre-order), subtree instances, the `T` reply's XML."""
    nodes: list[BtNode]
    instances: list[tuple[str, str]]          # (tree ID, full path) per subtree instance, main tree first
    xml: str
    by_behaviour: dict[int, BtNode] = field(default_factory=dict)

    def buffer_order(self) -> list[int]:
        """The uids as Groot2's status buffer lists them: subtree instance by instance (creation order), each
        instance's own nodes (a SubTree node belongs to the tree that calls it) in uid order."""
        return [n.uid for _, path in self.instances for n in self.nodes if n.subtree == path]

    def uid_rows(self) -> list[tuple[int, str, str, str]]:
        """uid, registration, name, full path: the rows of btcpp_groot_ref --uids."""
        return [(n.uid, n.registration, n.name, n.full_path) for n in self.nodes]


def _models(defaults: dict[str, dict[str, str]]) -> ET.Element:
    """BT.CPP's built-in models and ours, sorted by ID. A node known to BT.CPP only from a <TreeNodesModel> (as
    btcpp_check and btcpp_groot_ref register ours) has untyped ports (BT::AnyTypeAllowed) without descriptions."""
    entries = {e.attrib["ID"]: e for e in ET.parse(BUILTIN_MODELS).getroot().find("TreeNodesModel")}
    for e in ET.fromstring(models_xml().split("-->", 1)[1]).find("TreeNodesModel"):
        model = ET.Element(e.tag, ID=e.attrib["ID"])
        for port in e:
            attrs = {"name": port.attrib["name"], "type": "BT::AnyTypeAllowed"}
            if "default" in port.attrib:
                attrs["default"] = port.attrib["default"]
            ET.SubElement(model, port.tag, attrs)
        entries[e.attrib["ID"]] = model
    out = ET.Element("TreeNodesModel")
    for key in sorted(entries):
        out.append(entries[key])
        defaults[key] = {p.attrib["name"]: p.attrib["default"] for p in entries[key]
                         if p.tag == "input_port" and p.attrib.get("default")}
    return out


def build_layout(tree: str | Path, root: py_trees.behaviour.Behaviour | None = None,
                 inputs: dict[str, str] | None = None) -> TreeLayout:
    """Number the tree of `tree` (with `inputs`, as it was loaded) as BT.CPP does; pair the nodes with the loaded
    py_trees tree `root` when given (a TreeError if the two disagree)."""
    path = resolve_tree_path(tree)
    doc = normalised_document(path, inputs)
    trees = {bt.attrib["ID"]: bt for bt in doc.findall("BehaviorTree")}
    defaults: dict[str, dict[str, str]] = {}
    models = _models(defaults)
    nodes: list[BtNode] = []
    instances: list[tuple[str, str]] = []
    out = ET.Element("root", BTCPP_format="4")
    written: list[ET.Element] = []

    def instance(tree_id: str, prefix: str, above: int | None) -> None:
        bt = ET.Element("BehaviorTree", ID=tree_id, _fullpath=prefix)
        written.append(bt)
        instances.append((tree_id, prefix))
        for child in trees[tree_id]:
            node(child, bt, prefix, above)

    def node(elem: ET.Element, parent: ET.Element, prefix: str, above: int | None) -> None:
        uid = len(nodes) + 1
        given = {k: v for k, v in elem.attrib.items() if k not in ("name", "ID")}
        if elem.tag == "SubTree":
            name = elem.attrib.get("name") or f"{elem.attrib['ID']}::{uid}"
            full = f"{prefix}/{name}" if prefix else name
            nodes.append(BtNode(uid, "SubTree", name, full, prefix, child=uid + 1, parent=above))
            ET.SubElement(parent, "SubTree", {"ID": elem.attrib["ID"], "_fullpath": full, "_uid": str(uid), **given})
            instance(elem.attrib["ID"], full, uid)
            return
        name = elem.attrib.get("name") or elem.tag
        nodes.append(BtNode(uid, elem.tag, name, f"{prefix}/{name}" if prefix else name, prefix, parent=above))
        filled = {k: v for k, v in defaults.get(elem.tag, {}).items() if k not in given}
        mine = ET.SubElement(parent, elem.tag, {"name": name, "_uid": str(uid), **given, **filled})
        for child in elem:
            node(child, mine, prefix, uid)

    instance(main_tree(path, doc).attrib["ID"], "", None)
    out.extend(written)
    out.append(models)
    ET.indent(out, space="    ")
    layout = TreeLayout(nodes, instances, ET.tostring(out, encoding="unicode") + "\n")
    if root is not None:
        _pair(layout, root, path)
    return layout


def layout_from_xml(xml: str) -> TreeLayout:
    """The layout back from a `T` reply or a .btlog header (ours or BT.CPP's): nodes by `_uid`, SubTree nodes
    expanded from the `<BehaviorTree>` of the same `_fullpath`; no py_trees nodes (a replay)."""
    try:
        doc = ET.fromstring(xml)
    except ET.ParseError as e:
        raise TreeError(f"the log's tree XML is malformed ({e})") from None
    by_path = {bt.attrib.get("_fullpath", ""): bt for bt in doc.findall("BehaviorTree")}
    nodes: list[BtNode] = []
    instances: list[tuple[str, str]] = []

    def instance(bt: ET.Element, prefix: str, above: int | None) -> None:
        instances.append((bt.attrib.get("ID", ""), prefix))
        for child in bt:
            node(child, prefix, above)

    def node(elem: ET.Element, prefix: str, above: int | None) -> None:
        if "_uid" not in elem.attrib:
            raise TreeError(f"node <{elem.tag}> under '{prefix}' has no _uid: not a Groot2 tree XML")
        uid = int(elem.attrib["_uid"])
        if elem.tag == "SubTree":
            full = elem.attrib.get("_fullpath", "")
            name = full.rsplit("/", 1)[-1]
            nodes.append(BtNode(uid, "SubTree", name, full, prefix, child=uid + 1, parent=above))
            if full not in by_path:
                raise TreeError(f"SubTree {full} has no <BehaviorTree _fullpath=\"{full}\">")
            instance(by_path[full], full, uid)
            return
        name = elem.attrib.get("name", elem.tag)
        nodes.append(BtNode(uid, elem.tag, name, f"{prefix}/{name}" if prefix else name, prefix, parent=above))
        for child in elem:
            node(child, prefix, uid)

    if "" not in by_path:
        raise TreeError("the tree XML has no main <BehaviorTree _fullpath=\"\">")
    instance(by_path[""], "", None)
    nodes.sort(key=lambda n: n.uid)
    return TreeLayout(nodes, instances, xml)


def _pair(layout: TreeLayout, root: py_trees.behaviour.Behaviour, path: Path) -> None:
    behaviours = list(_preorder(root))
    plain = [n for n in layout.nodes if n.registration != "SubTree"]
    if len(plain) != len(behaviours):
        raise TreeError(f"{path}: the loaded tree has {len(behaviours)} nodes, BT.CPP's numbering {len(plain)}")
    for n, b in zip(plain, behaviours):
        if type(b).__name__ != n.registration:
            raise TreeError(f"{path}: node {n.full_path} is a {n.registration} in the file but a "
                            f"{type(b).__name__} in the loaded tree")
        n.behaviour = b
        layout.by_behaviour[id(b)] = n


def _preorder(node):
    yield node
    for c in node.children:
        yield from _preorder(c)
