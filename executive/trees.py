"""Task trees: BehaviorTree.CPP v4 XML files (trees/*.xml), loaded with py_trees' own parser.

One form for every tree, read the same way by BT.CPP, Groot2 and this loader: the main tree calls the task tree
as a `<SubTree>` whose attributes are the tree's inputs (`task`, `partition`, `similarity`, ...), each with its
default in the file's `<TreeNodesModel>` `<SubTree>` entry; nodes inside read them as `{partition}`. The runner
overrides an input by rewriting that call's attribute. Every attribute of our nodes is a declared port, and
trees/models/compservo_nodes.xml (`compservo tree --models`) is their `<TreeNodesModel>`.

The parser (`py_trees.parsers.behaviour_tree_xml`) builds the tree; our nodes come from a registry that binds the
episode's `SkillContext` to each constructor (functools.partial, the parser's documented way to inject
dependencies). Before parsing, `check_tree` walks the document once (ElementTree) so that an unknown node, a
missing or unknown port, a constant that does not convert, or a BT.CPP feature this executive does not run
(scripting attributes, `Script` nodes, ...) is reported naming the file, the node and the port or feature. A file
as Groot2 saves it (no `main_tree_to_execute`: the first tree is the main one; `_description` attributes; models
inline) loads as it is.
"""
from __future__ import annotations

import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import py_trees
from py_trees.parsers.behaviour_tree_xml import XMLParserError, parse_behaviour_tree_xml
from py_trees.ports_utils import convert_str_to_type

from executive.context import SkillContext
from executive.nodes.registry import BTCPP, NODES, node_registry
from robots.errors import CompservoError


_STRUCTURAL = {"root", "behaviortree", "subtree", "subtreeplus", "treenodesmodel"}
# Groot2's editor metadata: carries no behaviour, dropped before parsing (`_autoremap="false"` is the default).
_METADATA_ATTRIBUTES = {"_description", "_uid", "_fullpath", "_autoremap"}
# BT.CPP features that need its scripting language or its clock; named, never silently ignored.
_SCRIPTING_ATTRIBUTES = {"_skipIf", "_successIf", "_failureIf", "_while", "_onSuccess", "_onFailure", "_onHalted",
                         "_post"}
_UNSUPPORTED_BTCPP_NODES = {"Script", "ScriptCondition", "SetBlackboard", "UnsetBlackboard", "Precondition",
                            "RunOnce", "Switch2", "Switch3", "Switch4", "Switch5",
                            "Switch6", "IfThenElse", "WhileDoElse", "ManualSelector", "LoopInt", "LoopDouble",
                            "LoopString", "LoopBool", "SkipUnlessUpdated", "WaitValueUpdate", "WasEntryUpdated",
                            "EntryUpdated", "TestNode"}


def _shipped_trees_dir() -> Path:
    """trees/ beside the sources (a checkout, an editable install), else where `pip install .` put them."""
    here = Path(__file__).resolve().parent.parent / "trees"
    return here if here.is_dir() else Path(sys.prefix) / "share" / "compservo" / "trees"


TREES_DIR = _shipped_trees_dir()


class TreeError(CompservoError):
    """A tree file that cannot be loaded; the message names the file, the node and the port."""


def resolve_tree_path(tree: str | Path) -> Path:
    """A tree path as given, or a name from the shipped trees/ folder ("shape_sort" -> trees/shape_sort.xml)."""
    p = Path(tree)
    if p.exists():
        return p
    shipped = TREES_DIR / (p.name if p.suffix == ".xml" else f"{p.name}.xml")
    if not p.parent.parts and shipped.exists():
        return shipped
    raise TreeError(f"tree file {p} not found (shipped trees: "
                    f"{', '.join(sorted(x.stem for x in TREES_DIR.glob('*.xml')))})")


def _document(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise TreeError(f"{path}: malformed XML ({e})") from None


def main_tree(path: Path, root: ET.Element | None = None) -> ET.Element:
    """The tree BT.CPP would run: `main_tree_to_execute`, else the first <BehaviorTree> (as Groot2 saves files)."""
    root = _document(path) if root is None else root
    trees = {bt.attrib.get("ID"): bt for bt in root.findall("BehaviorTree")}
    if not trees:
        raise TreeError(f"{path}: no <BehaviorTree> element")
    main_id = root.attrib.get("main_tree_to_execute") or next(iter(trees))
    if main_id not in trees:
        raise TreeError(f"{path}: main_tree_to_execute='{main_id}' names no <BehaviorTree> "
                        f"(have: {', '.join(map(str, trees))})")
    return trees[main_id]


def task_call(path: Path, root: ET.Element | None = None) -> ET.Element:
    """The main tree's `<SubTree>` call of the task tree, whose attributes are the tree's inputs."""
    root = _document(path) if root is None else root
    bt = main_tree(path, root)
    stray = sorted(set(bt.attrib) - {"ID"} - _METADATA_ATTRIBUTES)
    if stray:
        raise TreeError(f"{path}: <BehaviorTree ID='{bt.attrib.get('ID')}'> has attributes {', '.join(stray)}, which "
                        f"BehaviorTree.CPP does not read; give the tree's inputs on a <SubTree> call of the task tree "
                        f"from the main tree, as the shipped trees do (trees/shape_sort.xml)")
    children = list(bt)
    if len(children) != 1 or children[0].tag != "SubTree" or "ID" not in children[0].attrib:
        raise TreeError(f"{path}: the main tree must call the task tree as its one child, "
                        f"<SubTree ID=\"...\" task=\"...\" .../> (found "
                        f"{', '.join('<' + c.tag + '>' for c in children) or 'nothing'})")
    return children[0]


def _subtree_defaults(root: ET.Element, tree_id: str) -> dict[str, str]:
    """Input defaults of a subtree from the file's <TreeNodesModel><SubTree ID=...> entry."""
    out = {}
    for model in root.iter("TreeNodesModel"):
        for entry in model.findall("SubTree"):
            if entry.attrib.get("ID") == tree_id:
                out.update({p.attrib["name"]: p.attrib["default"] for p in entry
                            if p.tag in ("input_port", "inout_port") and "name" in p.attrib and "default" in p.attrib})
    return out


def tree_inputs(path: str | Path) -> dict[str, str]:
    """The tree's inputs (task, partition, ...): the task call's attributes over its model's defaults."""
    path = Path(path)
    root = _document(path)
    call = task_call(path, root)
    given = {k: v for k, v in call.attrib.items() if k not in ("ID", "name") and k not in _METADATA_ATTRIBUTES}
    return {**_subtree_defaults(root, call.attrib["ID"]), **given}


def check_tree(path: Path) -> None:
    """Name the file, node and port of the first problem a parse would hit (see module docstring)."""
    root = _document(path)
    task_call(path, root)          # no main tree, or inputs in a form BT.CPP does not read: reported first
    ids = {bt.attrib.get("ID") for bt in root.findall("BehaviorTree")}
    # Only nodes inside <BehaviorTree> elements: Groot2's <TreeNodesModel> describes node types, it builds nothing.
    for elem in (e for bt in root.findall("BehaviorTree") for e in bt.iter()):
        tag = elem.tag
        name = elem.attrib.get("name", tag)
        where = f"{path}: node <{tag}> '{name}'"
        scripting = sorted(set(elem.attrib) & _SCRIPTING_ATTRIBUTES)
        if scripting:
            raise TreeError(f"{where}: unsupported BehaviorTree.CPP feature: the scripting attribute {scripting[0]}")
        if elem.attrib.get("_autoremap", "false").lower() != "false":
            raise TreeError(f"{where}: unsupported BehaviorTree.CPP feature: _autoremap=\"true\" (remap each port "
                            f"explicitly)")
        if tag in _UNSUPPORTED_BTCPP_NODES:
            raise TreeError(f"{where}: unsupported BehaviorTree.CPP feature: the {tag} node")
        if tag == "SubTree" and elem.attrib.get("ID") not in ids:
            raise TreeError(f"{where}: calls a tree '{elem.attrib.get('ID')}' the file does not define "
                            f"(have: {', '.join(sorted(map(str, ids)))})")
        if tag.lower() in _STRUCTURAL:
            continue
        cls = NODES.get(tag) or BTCPP.get(tag)
        if cls is None:
            raise TreeError(f"{where}: unknown node (compservo's: {', '.join(sorted(NODES))}; BehaviorTree.CPP's: "
                            f"{', '.join(sorted(BTCPP))})")
        ports = {**cls.input_ports(), **cls.output_ports()}
        for attr, value in elem.attrib.items():
            if attr == "name" or attr in _METADATA_ATTRIBUTES:
                continue
            if attr not in ports:
                raise TreeError(f"{where}: unknown port '{attr}' (its ports: {', '.join(sorted(ports)) or 'none'})")
            if value.startswith("{") and value.endswith("}"):
                continue
            want = ports[attr].data_type
            try:
                ok = convert_str_to_type(value, want)[0]
            except (ValueError, TypeError):
                ok = False
            if not ok:
                raise TreeError(f"{where}: port '{attr}'='{value}' is not a valid {getattr(want, '__name__', want)}")
        for port, info in cls.input_ports().items():
            if info.required and not info.has_default and port not in elem.attrib:
                raise TreeError(f"{where}: missing port '{port}' ({info.description})")


def load_tree(tree: str | Path, context: SkillContext | None = None,
              inputs: dict[str, str] | None = None) -> py_trees.behaviour.Behaviour:
    """Build the tree of `tree` (a path or a shipped tree's name) for `context`; `inputs` override its inputs."""
    path = resolve_tree_path(tree)
    check_tree(path)
    declared = tree_inputs(path)
    overrides = {k: str(v) for k, v in (inputs or {}).items() if v is not None}
    unknown = sorted(set(overrides) - set(declared))
    if unknown:
        raise TreeError(f"{path}: the tree has no input {', '.join(unknown)} "
                        f"(its inputs: {', '.join(sorted(declared)) or 'none'})")
    root = normalised_document(path, overrides)
    main_id = main_tree(path, root).attrib["ID"]
    # The parser reads a file: the normalised document goes to a temporary one, imports resolved beside the original.
    with tempfile.TemporaryDirectory(prefix="compservo-tree-") as tmp:
        normalised = Path(tmp) / path.name
        ET.ElementTree(root).write(normalised, encoding="unicode")
        try:
            return parse_behaviour_tree_xml(str(normalised), main_tree_id=main_id,
                                            node_registry=node_registry(context),
                                            search_paths=[str(path.resolve().parent)])
        except (XMLParserError, ValueError, TypeError, KeyError, NotImplementedError, AssertionError) as e:
            raise TreeError(f"{path}: {str(e).replace(str(normalised), str(path))}") from None


def normalised_document(tree: str | Path, inputs: dict[str, str] | None = None) -> ET.Element:
    """The document a tree is built from: the task call's inputs filled in (`inputs` over the file's), Groot2's
    metadata dropped. The Groot2 monitor and the .btlog header describe this same document."""
    path = resolve_tree_path(tree)
    root = _document(path)
    declared = tree_inputs(path)
    task_call(path, root).attrib.update({**declared, **{k: str(v) for k, v in (inputs or {}).items() if v is not None}})
    for elem in root.iter():
        for attr in _METADATA_ATTRIBUTES & set(elem.attrib):
            del elem.attrib[attr]
    return root


def input_overrides(partition: int | None = None, similarity: str | None = None,
                    combiner: str | None = None) -> dict[str, str]:
    """The tree inputs a caller sets (None keeps the tree's own), as the strings a tree file holds."""
    given = {"partition": partition, "similarity": similarity, "combiner": combiner}
    return {k: str(v) for k, v in given.items() if v is not None}
