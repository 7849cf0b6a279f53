"""Task trees: BehaviorTree.CPP v4 XML files (trees/*.xml), loaded with py_trees' own parser.

The parser (`py_trees.parsers.behaviour_tree_xml`) builds the tree; our nodes come from a registry that binds the
episode's `SkillContext` to each constructor (functools.partial, the parser's documented way to inject
dependencies). Top-level attributes of the main <BehaviorTree> are the tree's inputs (`partition`, `similarity`,
...): nodes read them as `{partition}`, and the runner overrides them through the parser's `input_mappings`.
The tree's task is the main tree's `task` attribute.

Before parsing, `check_tree` walks the document once (ElementTree, no parser of our own) so that an unknown node, a
missing or unknown port, or a constant that does not convert is reported naming the file, the node and the port:
the parser itself raises on the first problem with messages that do not name the file, and it passes unknown
attributes on to constructors, where they surface as a TypeError.
"""
from __future__ import annotations

import functools
import inspect
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import py_trees
from py_trees.parsers.behaviour_tree_xml import (
    COMPOSITE_NODES_TAGS,
    DECORATOR_NODES,
    XMLParserError,
    parse_behaviour_tree_xml,
)
from py_trees.ports_utils import collect_type_hints, convert_str_to_type

from executive.decorators import DECORATORS
from robots.errors import CompservoError
from skills.behaviours import BEHAVIOURS, SkillContext

NODES = {cls.__name__: cls for cls in (*BEHAVIOURS, *DECORATORS)}
_STRUCTURAL = {"root", "behaviortree", "subtree", "subtreeplus", "treenodesmodel"}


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
    root = _document(path) if root is None else root
    trees = {bt.attrib.get("ID"): bt for bt in root.findall("BehaviorTree")}
    if not trees:
        raise TreeError(f"{path}: no <BehaviorTree> element")
    main_id = root.attrib.get("main_tree_to_execute") or next(iter(trees))
    if main_id not in trees:
        raise TreeError(f"{path}: main_tree_to_execute='{main_id}' names no <BehaviorTree> "
                        f"(have: {', '.join(map(str, trees))})")
    return trees[main_id]


def tree_inputs(path: str | Path) -> dict[str, str]:
    """The main tree's top-level attributes (task and inputs such as partition), as written in the file."""
    bt = main_tree(Path(path))
    return {k: v for k, v in bt.attrib.items() if k != "ID"}


def _constructor_params(cls) -> set[str]:
    return {n for c in cls.__mro__ if "__init__" in vars(c)
            for n in inspect.signature(c.__init__).parameters} - {"self", "args", "kwargs"}


def check_tree(path: Path) -> None:
    """Name the file, node and port of the first problem a parse would hit (see module docstring)."""
    root = _document(path)
    main_tree(path, root)          # no main tree: reported before any node
    # Only nodes inside <BehaviorTree> elements: Groot2's <TreeNodesModel> describes node types, it builds nothing.
    for elem in (e for bt in root.findall("BehaviorTree") for e in bt.iter()):
        tag = elem.tag
        name = elem.attrib.get("name", tag)
        where = f"{path}: node <{tag}> '{name}'"
        if tag.lower() in _STRUCTURAL or tag.lower() in COMPOSITE_NODES_TAGS or tag.lower() in DECORATOR_NODES:
            continue
        if tag not in NODES:
            raise TreeError(f"{where}: unknown node (known: {', '.join(sorted(NODES))}, and py_trees' "
                            f"Sequence, Fallback, Parallel and decorators)")
        cls = NODES[tag]
        ports = {**cls.input_ports(), **cls.output_ports()}
        params = _constructor_params(cls) - {"name", "context", "child", "children", "behaviour_class_name"}
        for attr, value in elem.attrib.items():
            if attr == "name":
                continue
            if attr not in ports and attr not in params:
                known = sorted(set(ports) | params)
                raise TreeError(f"{where}: unknown port '{attr}' (its ports: {', '.join(known) or 'none'})")
            want = ports[attr].data_type if attr in ports else collect_type_hints(cls).get(attr, str)
            if value.startswith("{") and value.endswith("}"):
                if attr not in ports:
                    raise TreeError(f"{where}: '{attr}' is a constant parameter, not a port; give a value, not {value}")
                continue
            try:
                ok = convert_str_to_type(value, want)[0]
            except (ValueError, TypeError):
                ok = False
            if not ok:
                raise TreeError(f"{where}: port '{attr}'='{value}' is not a valid {getattr(want, '__name__', want)}")
        for port, info in cls.input_ports().items():
            if info.required and not info.has_default and port not in elem.attrib:
                raise TreeError(f"{where}: missing port '{port}' ({info.description})")


def node_registry(context: SkillContext | None) -> dict:
    """Our nodes for the parser, with the episode's context bound; with None, for inspection only."""
    reg = dict(py_trees.ports.get_ports_registry())
    for name, cls in NODES.items():
        reg[name] = functools.partial(cls, context=context) if "context" in _constructor_params(cls) else cls
    return reg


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
    try:
        return parse_behaviour_tree_xml(str(path), node_registry=node_registry(context),
                                        input_mappings=overrides or None)
    except (XMLParserError, ValueError, TypeError, KeyError, NotImplementedError, AssertionError) as e:
        raise TreeError(f"{path}: {e}") from None
