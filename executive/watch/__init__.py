"""Watching a running tree: Groot2's monitor (groot.py), a .btlog (btlog.py) and a page in the browser
(view_server.py), fed from one status snapshot per tick.

`Watch` is the one observer the tick loop knows (`tick_tree(..., watch=...)`): after each tick it reads the tree's
statuses once (statuses.py) and hands the snapshot to each watcher. Watchers only read: they never touch the RNG,
the robot's motion or the tree, so an episode is the same with and without them.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Protocol

import py_trees

from executive.watch.statuses import Snapshot, StatusTracker
from executive.watch.uids import TreeLayout, build_layout


class Watcher(Protocol):
    def open(self, watch: "Watch") -> None: ...
    def tick(self, snapshot: Snapshot) -> None: ...
    def close(self) -> None: ...


class Watch:
    """The run's watchers, the tree's BT.CPP layout and the status tracker they share."""

    def __init__(self, tree: str | Path, root: py_trees.behaviour.Behaviour, watchers: list,
                 inputs: dict[str, str] | None = None, context=None, robot=None):
        self.tree = tree
        self.layout: TreeLayout = build_layout(tree, root, inputs)
        self.root, self.context, self.robot = root, context, robot
        self.watchers = list(watchers)
        self.tracker = StatusTracker(self.layout)
        self.last: Snapshot = self.tracker.initial()
        self.t0: float | None = None
        self.finished = False
        self.seconds: list[float] = []          # wall time of each after_tick: what watching costs a tick

    def start(self, t_seconds: float) -> None:
        """Before the first tick, at robot time `t_seconds` (the timestamps' origin)."""
        self.t0 = t_seconds
        for w in self.watchers:
            w.open(self)

    def after_tick(self, tick: int, t_seconds: float) -> None:
        """After tick `tick` (1, 2, ...), which ran at robot time `t_seconds`."""
        start = time.perf_counter()
        self.last = self.tracker.update(tick, round((t_seconds - self.t0) * 1e6))
        for w in self.watchers:
            w.tick(self.last)
        self.seconds.append(time.perf_counter() - start)

    def close(self, t_seconds: float | None = None) -> None:
        """After the run; at robot time `t_seconds`, the statuses once more (a halt sends nodes back to IDLE)."""
        if t_seconds is not None and self.t0 is not None and not self.finished:
            snap = self.tracker.update(self.last.tick, round((t_seconds - self.t0) * 1e6))
            if snap.changes:
                self.last = snap
                for w in self.watchers:
                    w.tick(snap)
        self.finished = True
        errors = []
        for w in self.watchers:
            try:
                w.close()
            except Exception as e:          # every watcher gets closed; the first failure is raised after
                errors.append(e)
        if errors:
            raise errors[0]
