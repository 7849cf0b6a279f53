"""py_trees statuses as BehaviorTree.CPP's, and the transitions of a run, found once per tick by comparing them.

BT.CPP's NodeStatus: 0 IDLE, 1 RUNNING, 2 SUCCESS, 3 FAILURE, 4 SKIPPED (py_trees has no SKIPPED). py_trees'
INVALID (never ticked, or halted: `stop(Status.INVALID)`) is IDLE. Groot2's status buffer shows a node that went
back to IDLE as 10 + the status it had before, as BT.CPP's Groot2Publisher does; transitions (the .btlog, the
monitor's recording) carry the raw status, IDLE included.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from py_trees.common import Status

from executive.watch.uids import TreeLayout

IDLE, RUNNING, SUCCESS, FAILURE, SKIPPED = range(5)
NAMES = {IDLE: "IDLE", RUNNING: "RUNNING", SUCCESS: "SUCCESS", FAILURE: "FAILURE", SKIPPED: "SKIPPED"}
_BTCPP = {Status.INVALID: IDLE, Status.RUNNING: RUNNING, Status.SUCCESS: SUCCESS, Status.FAILURE: FAILURE}


def btcpp_status(status: Status) -> int:
    return _BTCPP[status]


def shown(raw: int, before: int) -> int:
    """The status buffer's value of a node: 10 + its previous status when it went back to IDLE."""
    return 10 + before if raw == IDLE and before != IDLE else raw


@dataclass(frozen=True)
class Snapshot:
    """The tree after one tick: shared by every watcher of the run."""
    tick: int
    t_us: int                                  # microseconds on the robot's clock since the run started
    raw: tuple[int, ...]                       # per node, by uid - 1
    shown: tuple[int, ...]
    changes: tuple[tuple[int, int], ...]       # (uid, raw status) of the nodes that changed in this tick
    order: tuple[int, ...] = ()                # the status buffer's uid order (TreeLayout.buffer_order)

    def status_buffer(self) -> bytes:
        """Groot2's `S` reply: u16 LE uid + u8 status per node, subtree instance by instance as BT.CPP lists them."""
        return b"".join(struct.pack("<HB", uid, self.shown[uid - 1]) for uid in self.order)


class StatusTracker:
    """Turns the tree's statuses into BT.CPP's after each tick; only the nodes that changed are reported."""

    def __init__(self, layout: TreeLayout):
        nodes = layout.nodes
        # A SubTree node reads its tree's root; every other node its own behaviour.
        self._sources = [(n.behaviour if n.behaviour is not None else nodes[n.child - 1].behaviour) for n in nodes]
        if any(b is None for b in self._sources):
            raise ValueError("the layout is not paired with a loaded tree (build_layout(..., root))")
        self._order = tuple(layout.buffer_order())
        self._raw = [IDLE] * len(nodes)
        self._shown = [IDLE] * len(nodes)

    def initial(self) -> Snapshot:
        return Snapshot(0, 0, tuple(self._raw), tuple(self._shown), (), self._order)

    def update(self, tick: int, t_us: int) -> Snapshot:
        changes = []
        raw, show = self._raw, self._shown
        for i, b in enumerate(self._sources):
            s = _BTCPP[b.status]
            if s != raw[i]:
                show[i] = shown(s, raw[i])
                raw[i] = s
                changes.append((i + 1, s))
        return Snapshot(tick, t_us, tuple(raw), tuple(show), tuple(changes), self._order)


def transition_bytes(t_us: int, uid: int, status: int) -> bytes:
    """One 9-byte transition: u48 LE microseconds, u16 LE uid, u8 raw status (the .btlog and Groot2's `t`)."""
    return t_us.to_bytes(6, "little") + struct.pack("<HB", uid, status)
