"""The browser page: the standard library's HTTP server, plain JavaScript and SVG (static/), server-sent events.

`ViewServer` serves 127.0.0.1 (or `host`) on `port` (0: any free one) and binds at construction, so a port in use
is reported before a run starts. Live, it is a watcher: after each tick the tick loop hands it the snapshot; it keeps
only the latest of each kind of message (statuses, plan, blackboard, image) and the page's event stream sends a
client whatever is newer than what it has, so a slow or reconnecting client catches up with the present. The wrist
image is copied at most every IMAGE_PERIOD_S of wall time while a page is connected, and encoded to PNG in the
HTTP thread when asked for. In a replay the page gets the whole timeline at once and steps through it itself.
"""
from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from robots.errors import CompservoError
from executive.watch.page_data import describe, plan_payload, tree_payload
from executive.watch.statuses import Snapshot
from executive.watch.uids import layout_from_xml

STATIC = Path(__file__).with_name("static")
IMAGE_PERIOD_S = 0.5
BLACKBOARD_PERIOD_S = 0.25
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".css": "text/css"}


class ViewServer:
    def __init__(self, port: int = 0, host: str = "127.0.0.1"):
        try:
            self._http = ThreadingHTTPServer((host, port), _Handler)
        except OSError as e:
            raise CompservoError(f"view page: port {port} on {host} is in use or cannot be bound ({e.strerror}); "
                                 f"choose another with --port (or --view PORT)") from None
        self._http.daemon_threads = True
        self._http.view = self
        self.host, self.port = host, self._http.server_address[1]
        self.url = f"http://{host}:{self.port}/"
        self._cond = threading.Condition()
        self._latest: dict[str, tuple[int, str]] = {}       # kind -> (sequence number, JSON text)
        self._seq = 0
        self._image = None                                 # (sequence number, RGB array) of the latest copy
        self._png: tuple[int, bytes] | None = None
        self.clients = 0
        self.closing = False
        self._watch = None
        self.images: Path | None = None
        self._events_seen = 0
        self._bb_at = self._image_at = 0.0
        self._thread = threading.Thread(target=self._http.serve_forever, name="view-page", daemon=True)
        self._thread.start()

    def publish(self, kind: str, payload) -> None:
        text = json.dumps(payload, separators=(",", ":"))
        with self._cond:
            self._seq += 1
            self._latest[kind] = (self._seq, text)
            self._cond.notify_all()

    def updates(self, seen: dict[str, int], timeout: float) -> list[tuple[str, int, str]]:
        """Messages newer than `seen` (kind -> sequence number); waits up to `timeout` for one."""
        def newer():
            return [(k, s, t) for k, (s, t) in self._latest.items() if s > seen.get(k, 0)]
        with self._cond:
            self._cond.wait_for(lambda: newer() or self.closing, timeout)
            return sorted(newer(), key=lambda m: m[1])

    def png(self) -> bytes | None:
        """The latest wrist image as PNG, encoded once per copy."""
        image = self._image
        if image is None:
            return None
        if self._png is None or self._png[0] != image[0]:
            import cv2
            ok, buf = cv2.imencode(".png", image[1][..., ::-1])
            self._png = (image[0], buf.tobytes())
        return self._png[1]

    # --- live: the watcher ------------------------------------------------------------------------------------
    def open(self, watch) -> None:
        self._watch = watch
        self.publish("tree", tree_payload(layout_from_xml(watch.layout.xml), Path(str(watch.tree)).name))
        self.publish("mode", {"mode": "live"})
        self._status(watch.last)

    def _status(self, snap: Snapshot) -> None:
        self.publish("status", {"tick": snap.tick, "t_us": snap.t_us, "shown": list(snap.shown)})

    def tick(self, snapshot: Snapshot) -> None:
        watch = self._watch
        if snapshot.changes:
            self._status(snapshot)
        events = getattr(watch.context, "events", None)
        if events is not None and len(events) != self._events_seen:
            self._events_seen = len(events)
            self.publish("plan", plan_payload(events))
        if not self.clients:
            return
        now = time.perf_counter()
        if snapshot.changes and now - self._bb_at >= BLACKBOARD_PERIOD_S:
            self._bb_at = now
            self.publish("blackboard", self._blackboard(watch.layout.instances))
        last_rgb = getattr(watch.robot, "last_measured_rgb", None)
        if last_rgb is not None and now - self._image_at >= IMAGE_PERIOD_S:
            rgb = last_rgb()
            if rgb is not None:
                self._image_at = now
                self._image = (snapshot.tick, rgb.copy())       # the robot keeps writing its own array
                self.publish("image", {"tick": snapshot.tick, "t_us": snapshot.t_us})

    @staticmethod
    def _blackboard(instances: list[tuple[str, str]]) -> dict:
        import py_trees
        storage = dict(py_trees.blackboard.Blackboard.storage)
        out = {}
        for _, path in instances:
            prefix = f"/{path}/" if path else "/"
            entries = {k[len(prefix):]: describe(v) for k, v in storage.items()
                       if k.startswith(prefix) and "/" not in k[len(prefix):]}
            if entries:
                out[path or "ROOT"] = entries
        return out

    def close(self) -> None:
        """The run ended: the page says so and keeps its last state (the server keeps serving)."""
        watch = self._watch
        if watch is not None:
            self._status(watch.last)
            root = watch.root.status.value if watch.root is not None else ""
            self.publish("end", {"tick": watch.last.tick, "status": root})

    # --- replay ----------------------------------------------------------------------------------------------
    def replay(self, payload: dict, images: Path | None = None) -> None:
        """Serve a replay (page_data.replay_payload); `images` is the log's folder of kept wrist images."""
        self.images = images
        self.publish("tree", payload["tree"])
        self.publish("mode", {"mode": "replay"})
        self.publish("replay", {k: v for k, v in payload.items() if k != "tree"})

    def shutdown(self) -> None:
        with self._cond:
            self.closing = True
            self._cond.notify_all()
        self._http.shutdown()
        self._http.server_close()


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):        # quiet: the run's output is the command's
        pass

    def _send(self, code: int, body: bytes, kind: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):
        view: ViewServer = self.server.view
        route = self.path.split("?", 1)[0]
        if route in ("/", "/index.html"):
            route = "/index.html"
        if route == "/events":
            return self._events(view)
        if route == "/image.png":
            png = view.png()
            return self._send(200, png, "image/png") if png else self._send(404, b"no image yet", "text/plain")
        if route.startswith("/replay-image/") and view.images is not None:
            name = route.rsplit("/", 1)[1]
            f = view.images / name
            if name.endswith(".jpg") and name[:-4].isdigit() and f.is_file():
                return self._send(200, f.read_bytes(), "image/jpeg")
            return self._send(404, b"no such image", "text/plain")
        if route == "/state":
            with view._cond:
                state = {k: json.loads(t) for k, (_, t) in view._latest.items()}
            return self._send(200, json.dumps(state).encode(), "application/json")
        f = STATIC / route.lstrip("/")
        if route.count("/") == 1 and f.suffix in _TYPES and f.is_file():
            return self._send(200, f.read_bytes(), _TYPES[f.suffix])
        self._send(404, b"not found", "text/plain")

    def _events(self, view: ViewServer) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        seen: dict[str, int] = {}
        with view._cond:
            view.clients += 1
        try:
            self.wfile.write(b"retry: 1000\n\n")
            while not view.closing:
                messages = view.updates(seen, timeout=10.0)
                if not messages:
                    self.wfile.write(b": keep-alive\n\n")      # finds a client that went away
                for kind, seq, text in messages:
                    self.wfile.write(f"event: {kind}\nid: {seq}\ndata: {text}\n\n".encode())
                    seen[kind] = seq
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            pass
        finally:
            with view._cond:
                view.clients -= 1
            self.close_connection = True
