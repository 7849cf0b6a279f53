"""Drawings: a behaviour tree (Graphviz .dot text from py_trees' own dot export, or a PNG/SVG drawn with
matplotlib) and a demonstration graph with a plan through it (PNG).

Graphviz's `dot` program is not a Python wheel, so PNG and SVG do not depend on it: nodes are laid out top-down,
each leaf in its own column and each parent centred over its children. matplotlib is imported (Agg, no display)
only when something is drawn.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import py_trees

from robots.atomic import write_atomic, write_text_atomic
from robots.errors import CompservoError
from skills.planning import DemoGraph, Plan


RENDER_SUFFIXES = (".png", ".svg", ".dot")
_SHAPES = ((py_trees.composites.Sequence, "→", "#dbe9f6"), (py_trees.composites.Selector, "?", "#f6e3db"),
           (py_trees.composites.Parallel, "⇉", "#e6dbf6"))


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _label(node: py_trees.behaviour.Behaviour) -> tuple[str, str]:
    return node_label(type(node), node.name)


def node_label(kind_cls: type, name: str) -> tuple[str, str]:
    """A node's text and fill colour in the drawing, from its class and name (the browser page draws the same)."""
    kind = kind_cls.__name__
    short = name.rsplit(".", 1)[-1]
    if issubclass(kind_cls, py_trees.composites.Composite):
        sym, colour = next(((sym, colour) for base, sym, colour in _SHAPES if issubclass(kind_cls, base)),
                           ("", "#dddddd"))
        # The variant (ReactiveSequence, SequenceWithMemory, ...) matters; the plain ones are their symbol.
        plain = kind in ("Sequence", "Selector", "Fallback", "Parallel")
        return (f"{sym} {short}" if plain else f"{sym} {kind}\n{short}").strip(), colour
    if issubclass(kind_cls, py_trees.decorators.Decorator):
        return f"{kind}\n{short}", "#f6f1db"
    return f"{kind}\n{short}", "#dff3df"


def place_tree(root, children) -> tuple[dict[int, tuple[float, int]], int]:
    """Top-down positions by id(node): each leaf in its own column, each parent centred over its children;
    and the number of columns. `children(node)` lists a node's children."""
    pos: dict[int, tuple[float, int]] = {}
    column = [0]

    def place(node, depth: int) -> float:
        kids = children(node)
        if not kids:
            x = float(column[0])
            column[0] += 1
        else:
            xs = [place(c, depth + 1) for c in kids]
            x = (min(xs) + max(xs)) / 2
        pos[id(node)] = (x, depth)
        return x

    place(root, 0)
    return pos, column[0]


def render_tree(root: py_trees.behaviour.Behaviour, out: str | Path) -> Path:
    """The tree drawn to `out` (.png, .svg or .dot)."""
    out = Path(out)
    if out.suffix not in RENDER_SUFFIXES:
        raise CompservoError(f"cannot render to {out.name}: use one of {', '.join(RENDER_SUFFIXES)}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".dot":
        write_text_atomic(out, py_trees.display.dot_tree(root).to_string())
        return out
    plt = _pyplot()

    pos, columns = place_tree(root, lambda n: n.children)
    depth = 1 + max(d for _, d in pos.values())
    fig, ax = plt.subplots(figsize=(max(3.0, 2.6 * columns), 1.3 * depth + 0.4))
    for node in root.iterate():
        x, d = pos[id(node)]
        for c in node.children:
            cx, cd = pos[id(c)]
            ax.plot([x, cx], [-d, -cd], color="#555555", lw=1, zorder=1)
        text, colour = _label(node)
        ax.text(x, -d, text, ha="center", va="center", fontsize=8, zorder=2,
                bbox={"boxstyle": "round,pad=0.4", "fc": colour, "ec": "#333333"})
    ax.set_xlim(-0.7, columns - 0.3)
    ax.set_ylim(-depth + 0.4, 0.6)
    ax.axis("off")
    fig.tight_layout()
    write_atomic(out, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return out


def render_graph(graph: DemoGraph, plan: Plan, path: str | Path) -> Path:
    """The demonstration graph: skill layers as columns, edges shaded by score, the plan in red, as a PNG."""
    plt = _pyplot()
    path = Path(path)
    layers = graph.layers
    n_max = max(len(l) for l in layers)
    fig, ax = plt.subplots(figsize=(2.6 * (len(layers) + 2), max(4.0, 0.32 * n_max + 1.5)))
    pos = {}
    for l, layer in enumerate(layers):
        for i, node in enumerate(layer):
            pos[node.key] = (l + 1, n_max - 1 - i * (n_max - 1) / max(1, len(layer) - 1) if len(layer) > 1 else n_max / 2)
    for l, E in enumerate(graph.edges):
        for i, a in enumerate(layers[l]):
            for j, b in enumerate(layers[l + 1]):
                (x0, y0), (x1, y1) = pos[a.key], pos[b.key]
                ax.plot([x0, x1], [y0, y1], color="0.4", alpha=float(np.clip(E[i, j], 0, 1)) * 0.5, lw=0.6)
    live, goal = (0, n_max / 2), (len(layers) + 1, n_max / 2)
    chain = [live] + [pos[n.key] for n in plan.nodes] + ([goal] if plan.goal_score is not None else [])
    ax.plot(*zip(*chain), color="crimson", lw=2.5, zorder=3)
    for (x0, y0), (x1, y1), s in zip(chain, chain[1:], plan.scores + ([plan.goal_score] if plan.goal_score else [])):
        ax.text((x0 + x1) / 2, (y0 + y1) / 2 + 0.15, f"{s:.2f}", color="crimson", ha="center", fontsize=8, zorder=4)
    for key, (x, y) in pos.items():
        ax.scatter([x], [y], s=30, color="steelblue", zorder=2)
        ax.text(x, y - 0.35, key, ha="center", fontsize=6)
    ax.scatter(*zip(*[live] + ([goal] if plan.goal_score is not None else [])), s=80, color="crimson", zorder=4)
    ax.text(live[0], live[1] + 0.4, "live", ha="center", color="crimson")
    if plan.goal_score is not None:
        ax.text(goal[0], goal[1] + 0.4, "goal", ha="center", color="crimson")
    ax.set_xticks(range(len(layers) + 2), ["live"] + ["+".join(s) for s in graph.skills] + ["goal"])
    ax.set_yticks([])
    ax.set_title(f"{graph.similarity.key()}: plan cost {plan.cost:.2f}")
    fig.tight_layout()
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path
