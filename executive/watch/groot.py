"""Groot2's monitor protocol, served as BehaviorTree.CPP 4.10's Groot2Publisher serves it.

ZeroMQ REP on PORT (requests) and PUB on PORT + 1 (BT.CPP's breakpoint notices; nothing is published here). A
request's first frame is 6 bytes: u8 protocol = 2, u8 type (ASCII), u32 LE id; the reply's first frame echoes them
and adds the 16-byte tree UUID, fixed for the server's life. Served: `T` the tree XML (uids.py), `S` the status
buffer (statuses.py), `B` msgpack blackboards of `;`-separated subtree instances (with `ROOT`), `r` start/stop
recording (start answers the epoch in us), `t` the transitions since the last `t` (9 bytes each). Breakpoint hooks
(`I R U D A X`) need a tree that can pause mid-tick; they, and anything else, answer BT.CPP's two error frames
`error`, message.

The server runs in a background thread and only reads what the tick loop hands it after each tick (the status
buffer, the recorded transitions) or a copy of the blackboard's storage, so it never changes the run.
"""
from __future__ import annotations

import struct
import threading
import uuid

import py_trees

from robots.errors import CompservoError
from executive.watch.statuses import Snapshot, transition_bytes

PROTOCOL = 2
DEFAULT_PORT = 1667
_HOOKS = set("IRUDAX")


def _plain(value):
    """A blackboard value as msgpack can carry it: scalars as they are, anything else by its type's name."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return f"<{type(value).__name__}>"


def _literal(value: str):
    """A port's text as BT.CPP's JSON export shows it: numbers as numbers, anything else as text."""
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value


def subtree_entries(layout) -> dict[str, dict]:
    """Each subtree instance's own blackboard entries as BT.CPP makes them: the constants its call gives it, and
    None for every other {key} its nodes name that the call does not remap to the caller's blackboard
    (py_trees keeps the constants inside the nodes and makes entries only when written)."""
    import xml.etree.ElementTree as ET
    doc = ET.fromstring(layout.xml)
    out: dict[str, dict] = {path: {} for _, path in layout.instances}
    remapped: dict[str, set] = {path: set() for _, path in layout.instances}
    for call in doc.iter("SubTree"):
        path = call.attrib.get("_fullpath")
        for k, v in call.attrib.items():
            if path is None or k in ("ID", "_fullpath", "_uid", "_autoremap"):
                continue
            if v.startswith("{") and v.endswith("}"):
                remapped[path].add(k)
            else:
                out[path][k] = _literal(v)
    for bt in doc.findall("BehaviorTree"):
        path = bt.attrib.get("_fullpath", "")
        for elem in bt.iter():
            for v in elem.attrib.values():
                key = v[1:-1] if v.startswith("{") and v.endswith("}") else None
                if key and key not in remapped[path] and key not in out[path]:
                    out[path][key] = None
    return out


def blackboards(layout, names: list[str]) -> dict:
    """BT.CPP's `B` reply before msgpack: `ROOT` and each named subtree instance (the main tree's ID or a full
    path) with its entries, or None for one without. py_trees keeps one storage: an instance's entries are its
    namespace's own keys (/PATH/KEY), over what its call gave it."""
    storage = dict(py_trees.blackboard.Blackboard.storage)     # a copy: the tick loop may write meanwhile
    given = subtree_entries(layout)
    main_id = layout.instances[0][0]
    paths = {main_id: ""} | {path: path for _, path in layout.instances[1:]}

    def entries(path: str) -> dict | None:
        prefix = f"/{path}/" if path else "/"
        found = dict(given.get(path, {}))
        found.update({k[len(prefix):]: _plain(v) for k, v in storage.items()
                      if k.startswith(prefix) and "/" not in k[len(prefix):]})
        return found or None

    out = {"ROOT": entries("")}
    for name in names:
        if name in paths:
            out[name] = entries(paths[name])
    return out


class GrootServer:
    """A watcher serving Groot2's monitor on 127.0.0.1:PORT (or `host`) and PORT + 1; binds at construction so
    that a port in use is reported before the run starts."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1"):
        import zmq
        self._zmq = zmq
        self.port, self.host = port, host
        self.uuid = uuid.uuid4().bytes
        self._ctx = zmq.Context()
        self._rep = self._ctx.socket(zmq.REP)
        self._pub = self._ctx.socket(zmq.PUB)
        for sock, p in ((self._rep, port), (self._pub, port + 1)):
            sock.setsockopt(zmq.LINGER, 0)
            try:
                sock.bind(f"tcp://{host}:{p}")
            except zmq.ZMQError as e:
                self._ctx.destroy(linger=0)
                raise CompservoError(f"Groot2 monitor: port {p} on {host} is in use or cannot be bound "
                                     f"({e.strerror}); choose another with --groot PORT (it uses PORT and PORT + 1)"
                                     ) from None
        self._lock = threading.Lock()
        self._xml = b""
        self._layout = None
        self._status = b""
        self._recording = False
        self._record_t0 = 0            # robot-clock us of the start of recording
        self._last_t_us = 0
        self._transitions: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="groot2-monitor", daemon=True)
        self.requests = 0

    # --- watcher ---------------------------------------------------------------------------------------------
    def open(self, watch) -> None:
        self._xml = watch.layout.xml.encode()
        self._layout = watch.layout
        self._status = watch.last.status_buffer()
        self._epoch_us = round(watch.t0 * 1e6)
        self._thread.start()

    def tick(self, snapshot: Snapshot) -> None:
        if not snapshot.changes:
            return
        buf = snapshot.status_buffer()
        with self._lock:
            self._status = buf
            self._last_t_us = snapshot.t_us
            if self._recording:
                t = max(0, snapshot.t_us - self._record_t0)
                self._transitions.extend(transition_bytes(t, uid, s) for uid, s in snapshot.changes)

    def close(self) -> None:
        """The run ended: the last statuses stay on offer until shutdown()."""

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self._ctx.destroy(linger=0)

    # --- the REP loop ----------------------------------------------------------------------------------------
    def _serve(self) -> None:
        zmq = self._zmq
        poller = zmq.Poller()
        poller.register(self._rep, zmq.POLLIN)
        while not self._stop.is_set():
            if not poller.poll(50):
                continue
            frames = self._rep.recv_multipart()
            self.requests += 1
            self._rep.send_multipart(self._answer(frames))

    def _error(self, message: str) -> list[bytes]:
        return [b"error", message.encode()]

    def _answer(self, frames: list[bytes]) -> list[bytes]:
        head = frames[0] if frames else b""
        if len(head) != 6:
            return self._error("wrong request header")
        protocol, kind, rid = struct.unpack("<BBI", head)
        if protocol != PROTOCOL:
            return self._error("protocol mismatch")
        kind = chr(kind)
        reply = struct.pack("<BBI", protocol, ord(kind), rid) + self.uuid
        with self._lock:
            if kind == "T":
                return [reply, self._xml]
            if kind == "S":
                return [reply, self._status]
            if kind == "t":
                out, self._transitions = b"".join(self._transitions), []
                return [reply, out]
            if kind == "r":
                if len(frames) != 2:
                    return self._error("must be 2 parts message")
                if frames[1] == b"start":
                    self._recording, self._transitions = True, []
                    self._record_t0 = self._last_t_us
                    return [reply, str(self._epoch_us + self._record_t0).encode()]
                if frames[1] == b"stop":
                    self._recording = False
                    return [reply]
                return self._error(f"unknown recording command {frames[1][:20]!r}: start or stop")
        if kind == "B":
            if len(frames) != 2:
                return self._error("must be 2 parts message")
            import msgpack
            names = [n for n in frames[1].decode(errors="replace").split(";") if n]
            return [reply, msgpack.packb(blackboards(self._layout, names))]
        if kind in _HOOKS:
            return self._error("breakpoints are not supported by compservo's monitor (py_trees cannot pause a "
                               "node mid-tick)")
        return self._error(f"unknown request type {kind!r}")

