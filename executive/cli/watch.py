"""Watching a run from the command line: `run`'s --groot, --btlog and --view, and the `view` verb (a replay)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from executive.cli.common import emit, verb
from executive.watch.groot import DEFAULT_PORT
from robots.errors import CompservoError


def add_watch_flags(p) -> None:
    """run's flags for watching the tree as it ticks (they change nothing in the episode)."""
    p.add_argument("--groot", nargs="?", type=int, const=DEFAULT_PORT, default=None, metavar="PORT",
                   help=f"serve Groot2's monitor as BehaviorTree.CPP's Groot2Publisher does, on PORT and PORT + 1 "
                        f"(default {DEFAULT_PORT}): in Groot2, Monitor, connect to the address and port")
    p.add_argument("--btlog", default=None, metavar="FILE.btlog",
                   help="write BT.CPP's FileLogger2 log (robot time): Groot2's Log Replay, or compservo view FILE")
    p.add_argument("--btlog-images", action="store_true",
                   help="with --btlog: keep the wrist image every 0.5 s of robot time in FILE.images/, for "
                        "compservo view")
    p.add_argument("--view", nargs="?", type=int, const=0, default=None, metavar="PORT",
                   help="serve the live page in the browser on PORT (default: a free port; the address is printed "
                        "to stderr)")
    p.add_argument("--listen", default="127.0.0.1", metavar="ADDR",
                   help="address the monitor and the page listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--linger", type=float, default=None, metavar="SECONDS",
                   help="keep the monitor and the page up this long after the run (default: with --view until "
                        "Ctrl-C, else 0)")


def watchers_for(args) -> tuple[list, list]:
    """(watchers, servers) for run's flags; servers bind here, so a port in use is an error before the run."""
    watchers, servers = [], []
    try:
        if args.groot is not None:
            from executive.watch.groot import GrootServer
            g = GrootServer(args.groot, args.listen)
            watchers.append(g)
            servers.append(g)
            print(f"compservo: Groot2 monitor on {args.listen}:{g.port} (and {g.port + 1})", file=sys.stderr)
        if args.view is not None:
            from executive.watch.view_server import ViewServer
            v = ViewServer(args.view, args.listen)
            watchers.append(v)
            servers.append(v)
            print(f"compservo: view page at {v.url}", file=sys.stderr)
    except CompservoError:
        shutdown(servers)
        raise
    if args.btlog_images and args.btlog is None:
        shutdown(servers)
        raise CompservoError("--btlog-images keeps images beside a log: give --btlog FILE.btlog too")
    if args.btlog is not None:
        from executive.watch.btlog import BtlogWriter
        watchers.append(BtlogWriter(args.btlog, images=args.btlog_images))
    return watchers, servers


def linger(args, servers: list) -> None:
    """After the run's output: keep the servers up as --linger says, then stop them."""
    try:
        if servers:
            seconds = args.linger if args.linger is not None else (None if args.view is not None else 0.0)
            if seconds is None:
                print("compservo: the run is over; the page stays up until Ctrl-C", file=sys.stderr)
                while True:
                    time.sleep(3600)
            time.sleep(seconds)
    except KeyboardInterrupt:
        pass
    finally:
        shutdown(servers)


def shutdown(servers: list) -> None:
    for s in servers:
        s.shutdown()


def register(sub) -> None:
    """Add this module's verbs to the `compservo` parser."""
    p = verb(sub, "view", cmd_view,
             help="replay a run's .btlog or result JSON in the browser",
             description="Serve a page on this machine that replays a run: the tree coloured by status, a "
                         "timeline slider through the ticks, the plan and parts at each moment. FILE is a .btlog "
                         "(compservo run --btlog, eval --btlogs, or BehaviorTree.CPP's FileLogger2) or an "
                         "episode's result JSON (run --json); each is read with the other when it lies beside it "
                         "with the same stem. For a live run: compservo run TREE --view.")
    p.add_argument("file", help="FILE.btlog or EPISODE.json")
    p.add_argument("--port", type=int, default=0, help="port (default: a free one; the address is printed)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--linger", type=float, default=None, metavar="SECONDS",
                   help="stop after this long (default: until Ctrl-C)")


def cmd_view(args) -> int:
    from executive.watch.page_data import replay_payload
    from executive.watch.view_server import ViewServer
    payload = replay_payload(args.file)          # a bad file is an error before anything listens
    server = ViewServer(args.port, args.host)
    from executive.watch.btlog import images_dir
    folder = images_dir(args.file if args.file.endswith(".btlog") else str(Path(args.file).with_suffix(".btlog")))
    server.replay(payload, folder if folder.is_dir() else None)
    out = {"url": server.url, "file": args.file, "frames": len(payload["frames"]),
           "nodes": len(payload["tree"]["nodes"]), "plans": len(payload["timeline"])}
    emit(args, out, [f"compservo view: {server.url} ({out['frames']} frames of {args.file}; Ctrl-C stops)"])
    sys.stdout.flush()
    try:
        if args.linger is None:
            while True:
                time.sleep(3600)
        time.sleep(args.linger)
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
    return 0
