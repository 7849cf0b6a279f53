"""A picture of the demonstration graph: skill layers as columns, edges shaded by score, the plan in red."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from skills.planning import DemoGraph, Plan  # noqa: E402


def render_graph(graph: DemoGraph, plan: Plan, path: str | Path) -> None:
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
    fig.savefig(path, dpi=120)
    plt.close(fig)
