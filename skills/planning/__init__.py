"""The demonstration graph and path search."""
from skills.planning.graph import COMBINERS, DemoGraph, Node, Plan, best_layered_path, edge_cost

__all__ = ["COMBINERS", "DemoGraph", "Node", "Plan", "best_layered_path", "edge_cost"]
