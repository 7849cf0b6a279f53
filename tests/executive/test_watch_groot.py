"""Our Groot2 monitor against BehaviorTree.CPP 4.10's own (btcpp_groot_ref), asked the same with the same probe, on
every shipped tree: the `T` reply (up to attribute order and whitespace), the UID-to-node map and the status
buffer's layout; then the statuses, the 10 + previous rule, recording and the error frames."""
from __future__ import annotations

import socket
import struct
import subprocess
import xml.etree.ElementTree as ET

import pytest
from py_trees.common import Status

from executive.trees import load_tree
from executive.watch import Watch
from executive.watch.uids import build_layout
from robots.errors import CompservoError
from watch_reference import MODELS, REF, SHIPPED, missing, probe, same_xml, uid_rows

pytestmark = pytest.mark.skipif(bool(missing()), reason=missing() or "")


def free_port() -> int:
    """A port whose successor is free too (the monitor uses PORT and PORT + 1)."""
    for _ in range(50):
        with socket.socket() as a, socket.socket() as b:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            try:
                b.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
            return port
    raise RuntimeError("no pair of free ports")


def serve(tree):
    from executive.watch.groot import GrootServer
    port = free_port()
    server = GrootServer(port)
    watch = Watch(tree, load_tree(tree), [server])
    watch.start(0.0)
    return port, watch, server


@pytest.mark.parametrize("tree", SHIPPED, ids=lambda p: p.stem)
def test_our_monitor_answers_as_btcpps_on_every_shipped_tree(tree, tmp_path, monkeypatch):
    import py_trees
    # Before the first tick: no entry written yet (py_trees' storage is one per process).
    monkeypatch.setattr(py_trees.blackboard.Blackboard, "storage", {})
    names = ";".join(["Main"] + [p for _, p in build_layout(tree).instances[1:]])
    port = free_port()
    ref = subprocess.Popen([str(REF), str(MODELS), str(tree), "--uids", str(tmp_path / "uids.tsv"), "--port",
                            str(port), "--wait-ms", "300", "--ticks", "0", "--linger-ms", "4000"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        theirs = probe(port, xml_out=tmp_path / "ref.xml", blackboard=names)
    finally:
        ref.kill()
        ref.wait()
    mine_port, watch, server = serve(tree)
    try:
        mine = probe(mine_port, xml_out=tmp_path / "mine.xml", blackboard=names)
    finally:
        watch.close()
        server.shutdown()
    assert same_xml((tmp_path / "mine.xml").read_bytes(), (tmp_path / "ref.xml").read_bytes())
    assert watch.layout.uid_rows() == uid_rows(tmp_path / "uids.tsv")
    # The same nodes in the same order (statuses may differ: the reference's tree is not ticked here either).
    assert [u for u, _ in mine["status_polls"][0]] == [u for u, _ in theirs["status_polls"][0]]
    assert mine["status_polls"][0] == theirs["status_polls"][0]          # all IDLE before the first tick
    assert len(mine["tree_uuid"]) == 32
    assert mine["blackboard"] == theirs["blackboard"]                    # ROOT, Main and every instance


def test_statuses_go_back_to_idle_as_ten_plus_the_last_and_recording_keeps_transitions(tmp_path):
    import zmq
    port, watch, server = serve(SHIPPED[0].parent / "shape_sort.xml")
    ctx = zmq.Context()
    s = ctx.socket(zmq.REQ)
    s.setsockopt(zmq.RCVTIMEO, 3000)
    s.connect(f"tcp://127.0.0.1:{port}")

    def ask(kind: str, *payload: bytes) -> list[bytes]:
        s.send_multipart([struct.pack("<BBI", 2, ord(kind), 7), *payload])
        return s.recv_multipart()

    try:
        assert len(ask("r", b"start")) == 2
        nodes = {n.name: n for n in watch.layout.nodes}
        seq, plan = nodes["steps"].behaviour, nodes["plan_path"].behaviour
        seq.status, plan.status = Status.RUNNING, Status.SUCCESS
        watch.after_tick(1, 0.0)
        plan.status = Status.INVALID                         # halted after it succeeded
        watch.after_tick(2, 0.05)
        head, buf = ask("S")
        statuses = dict(struct.iter_unpack("<HB", buf))
        assert statuses == {1: 1, 2: 1, 3: 12, 4: 0, 5: 0, 6: 0}   # the SubTree shows its root's status
        head, trans = ask("t")
        rows = [(int.from_bytes(trans[i:i + 6], "little"), *struct.unpack_from("<HB", trans, i + 6))
                for i in range(0, len(trans), 9)]
        assert rows == [(0, 1, 1), (0, 2, 1), (0, 3, 2), (50000, 3, 0)]
        assert ask("t")[1] == b""                            # handed out once
        assert ask("I")[0] == b"error"                      # breakpoints: BT.CPP's two error frames
        assert ask("Q")[0] == b"error"
        s.send_multipart([struct.pack("<BBI", 1, ord("T"), 7)])
        assert s.recv_multipart() == [b"error", b"protocol mismatch"]
    finally:
        s.close(0)
        ctx.term()
        watch.close()
        server.shutdown()


def test_a_port_in_use_is_one_line_naming_it_and_exit_2(capsys):
    from executive.cli import main
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["run", "shape_sort", "--groot", str(port), "--max-ticks", "1"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and f"port {port}" in err, err


def test_the_monitor_listens_on_127_0_0_1_only_unless_told():
    import zmq
    from executive.watch.groot import GrootServer
    server = GrootServer(free_port())
    try:
        for sock in (server._rep, server._pub):
            assert sock.getsockopt(zmq.LAST_ENDPOINT).decode().startswith("tcp://127.0.0.1:")
    finally:
        server.shutdown()


def test_a_port_in_use_is_one_error_naming_it():
    from executive.watch.groot import GrootServer
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(CompservoError, match=f"port {port} on 127.0.0.1 is in use"):
            GrootServer(port)


def test_the_layout_pairs_every_node_with_the_loaded_tree():
    for tree in SHIPPED:
        layout = build_layout(tree, load_tree(tree))
        assert all((n.behaviour is None) == (n.registration == "SubTree") for n in layout.nodes)
        assert ET.fromstring(layout.xml).tag == "root"
