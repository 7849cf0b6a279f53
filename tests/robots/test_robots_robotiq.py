"""The Robotiq 2F-85 client against a fake URCap socket server on 127.0.0.1: a thread that answers SET with `ack`
and GET with `VAR VALUE` as the URCap does, and simulates the gripper's variables behind it.

The fake's clock is its GETs: each one is a status cycle, in which an activation or a motion advances. A request
is taken (PRE echoes it, OBJ turns 0) a few cycles after its SET, longer than one `state()` poll, as a real gripper
takes it a moment after the ack; a motion moves STEP counts a cycle, so a full stroke takes several polls. Nothing
depends on wall-clock time except the timeout tests.
"""

from __future__ import annotations

import socket
import socketserver
import threading
import time

import pytest

from robots.errors import CompservoError
from robots.real.robotiq import RobotiqGripper

pytestmark = pytest.mark.timeout(10)   # a hang is a failure, never a stuck suite

STEP = 10                # counts per cycle: a full stroke is ~26 cycles, 5 or 6 polls of 5 GETs
TAKE_CYCLES = 8          # cycles from a SET GTO 1 until the gripper takes the request
ACTIVATION_CYCLES = 10
SHORT_TIMEOUT_S = 0.3


class FakeGripper:
    """The gripper's side of the URCap socket server: its variables and how they change."""

    def __init__(self, active: bool = False, position: int = 100):
        self.lock = threading.Lock()
        self.act, self.atr, self.gto, self.spe, self.force = (1 if active else 0), 0, 0, 0, 0
        self.sta = 3 if active else 0
        self.position = position           # measured: what GET POS answers
        self.requested = position          # what SET POS asked for
        self.pre = position                # the request taken, echoed by GET PRE
        self.obj = 3
        self.flt = 0
        self.take_in: int | None = None    # cycles until the pending request is taken
        self.activation_left = 0
        self.activation_fault = 0          # set: activation ends in this fault instead of STA 3
        self.object_at: int | None = None  # closing stops here on an object
        self.mode = "normal"               # "silent": read, never answer; "drop": close on the next command;
        #                                    "half": send half an answer, then close
        self.reply_override: str | None = None
        self.commands: list[str] = []
        self.port = 0

    def answer(self, line: str) -> str | None:
        """The reply line to one command; None: drop the connection; "": say nothing."""
        with self.lock:
            self.commands.append(line)
            if self.mode in ("drop", "half"):
                return None
            if self.mode == "silent":
                return ""
            if self.reply_override is not None:
                return self.reply_override
            words = line.split()
            if len(words) >= 3 and len(words) % 2 == 1 and words[0] == "SET":
                pairs = list(zip(words[1::2], words[2::2]))
                if any(name not in ("ACT", "ATR", "GTO", "POS", "SPE", "FOR") or not value.isdigit()
                       for name, value in pairs):
                    return "?"
                for name, value in pairs:   # in order, as the URCap applies them
                    self._set(name, int(value))
                return "ack"
            if len(words) == 2 and words[0] == "GET" and words[1] in ("STA", "PRE", "OBJ", "FLT", "POS"):
                self._cycle()
                value = {"STA": self.sta, "PRE": self.pre, "OBJ": self.obj, "FLT": self.flt,
                         "POS": self.position}[words[1]]
                return f"{words[1]} {value}"
            return "?"

    def _set(self, name: str, value: int) -> None:
        if name == "ACT":
            if value == 0:
                self.act, self.sta, self.gto, self.flt, self.take_in = 0, 0, 0, 0, None
            elif self.act == 0:   # activation starts on ACT rising from 0
                self.act, self.sta, self.activation_left = 1, 1, ACTIVATION_CYCLES
        elif name == "POS":
            self.requested = min(value, 255)
        elif name == "GTO":
            self.gto = value
            if value == 1:
                self.take_in = TAKE_CYCLES
        elif name == "ATR":
            self.atr = value
        elif name == "SPE":
            self.spe = value
        else:
            self.force = value

    def _cycle(self) -> None:
        if self.sta == 1:
            self.activation_left -= 1
            if self.activation_left <= 0:
                if self.activation_fault:
                    self.flt = self.activation_fault
                else:
                    self.sta, self.pre, self.obj = 3, self.position, 3
            return
        if self.sta != 3 or self.flt:
            return                         # not active, or a fault: the fingers stand still
        if self.take_in is not None:
            self.take_in -= 1
            if self.take_in <= 0:
                self.take_in, self.pre, self.obj = None, self.requested, 0
        if self.obj != 0:
            return
        if self.pre > self.position:       # closing
            nxt = min(self.position + STEP, self.pre)
            if self.object_at is not None and self.position <= self.object_at <= nxt:
                self.position, self.obj = self.object_at, 2
                return
            self.position = nxt
        else:
            self.position = max(self.position - STEP, self.pre)
        if self.position == self.pre:
            self.obj = 3


class _Handler(socketserver.StreamRequestHandler):
    def handle(self) -> None:
        fake: FakeGripper = self.server.fake
        for raw in self.rfile:
            reply = fake.answer(raw.decode("ascii").strip())
            if reply is None:
                if fake.mode == "half":
                    self.wfile.write(b"PO")
                return             # the server closes the connection
            if reply:
                self.wfile.write(reply.encode("ascii") + b"\n")


class _Server(socketserver.ThreadingTCPServer):
    daemon_threads = True
    block_on_close = False
    allow_reuse_address = True


def _serve(fake: FakeGripper):
    server = _Server(("127.0.0.1", 0), _Handler)
    server.fake = fake
    fake.port = server.server_address[1]
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    return server, thread


@pytest.fixture
def make_fake():
    """A fake gripper served on a free port; `make_fake(active=...)`."""
    running = []

    def make(**kwargs) -> FakeGripper:
        fake = FakeGripper(**kwargs)
        running.append(_serve(fake))
        return fake

    yield make
    for server, thread in running:
        server.shutdown()
        server.server_close()
        thread.join(1.0)


@pytest.fixture
def connected(make_fake):
    """(gripper, fake): a client connected to an active fake gripper at count 100."""
    fake = make_fake(active=True)
    gripper = RobotiqGripper("127.0.0.1", fake.port, timeout_s=SHORT_TIMEOUT_S)
    gripper.connect()
    yield gripper, fake
    gripper.close()


def _poll_to_end(gripper: RobotiqGripper, max_polls: int = 40) -> list:
    states = []
    for _ in range(max_polls):
        states.append(gripper.state())
        if not states[-1].moving:
            return states
    raise AssertionError(f"still moving after {max_polls} polls: {states[-1]}")


def _opening(count: int) -> float:
    return 0.085 * (255 - count) / 255


def test_connect_activates_a_reset_gripper_and_waits_for_it(make_fake):
    fake = make_fake(active=False)
    gripper = RobotiqGripper("127.0.0.1", fake.port, timeout_s=1.0)
    gripper.connect()
    try:
        assert fake.sta == 3
        sets = [c for c in fake.commands if c.startswith("SET")]
        assert sets == ["SET ACT 0 ATR 0", "SET ACT 1"]
        # It waited: STA was polled through the activation cycles, not read once.
        assert sum(c == "GET STA" for c in fake.commands) > ACTIVATION_CYCLES // 2
        assert gripper.state().fault == ""
    finally:
        gripper.close()


def test_connect_to_an_active_gripper_sends_no_activation(connected):
    gripper, fake = connected
    assert not [c for c in fake.commands if c.startswith("SET")]
    assert gripper.opening_m() == pytest.approx(_opening(100))
    assert gripper.max_opening_m == 0.085


def test_an_activation_fault_is_raised_with_its_code(make_fake):
    fake = make_fake(active=False)
    fake.activation_fault = 0x0D
    gripper = RobotiqGripper("127.0.0.1", fake.port, timeout_s=1.0)
    with pytest.raises(CompservoError, match=rf"127\.0\.0\.1:{fake.port}: cannot activate: fault 13 \(0x0D\)"):
        gripper.connect()
    with pytest.raises(CompservoError, match="not connected"):   # no half-connected, inactive gripper left
        gripper.state()


def test_close_then_open_are_polled_to_completion(connected):
    gripper, fake = connected
    gripper.start(close=True)
    assert fake.commands[-1] == "SET POS 255 SPE 255 FOR 128 GTO 1"
    first = gripper.state()
    # The request was not yet taken and OBJ still said "arrived" from before: the motion counts as running anyway.
    assert first.moving and fake.take_in is not None and fake.obj == 3
    states = _poll_to_end(gripper)
    assert len(states) >= 3 and all(s.moving for s in states[:-1])
    openings = [s.opening_m for s in states]
    assert openings == sorted(openings, reverse=True)
    end = states[-1]
    assert (end.moving, end.object_held, end.fault) == (False, False, "")
    assert end.opening_m == pytest.approx(0.0)
    assert end.motion.done and end.motion.error == ""

    gripper.start(close=False)
    states = _poll_to_end(gripper)
    assert len(states) >= 3
    assert states[-1].opening_m == pytest.approx(0.085)
    assert gripper.opening_m() == pytest.approx(0.085)


def test_calibrated_counts_are_the_requests_and_the_ends_of_the_stroke(make_fake):
    fake = make_fake(active=True)
    gripper = RobotiqGripper("127.0.0.1", fake.port, timeout_s=SHORT_TIMEOUT_S, open_count=3, closed_count=228)
    gripper.connect()
    try:
        gripper.start(close=True)
        assert fake.commands[-1].startswith("SET POS 228 ")
        assert _poll_to_end(gripper)[-1].opening_m == pytest.approx(0.0)
        gripper.start(close=False)
        assert fake.commands[-1].startswith("SET POS 3 ")
        assert _poll_to_end(gripper)[-1].opening_m == pytest.approx(0.085)
        fake.position = 228 - 225 // 2   # halfway along the calibrated stroke
        assert gripper.opening_m() == pytest.approx(0.085 * (225 // 2) / 225)
    finally:
        gripper.close()


def test_closing_on_an_object_stops_there_and_holds_it(connected):
    gripper, fake = connected
    fake.object_at = 170
    gripper.start(close=True)
    end = _poll_to_end(gripper)[-1]
    assert end.object_held and not end.moving and end.fault == ""
    assert end.opening_m == pytest.approx(_opening(170))
    # Opening releases it: no object on the way out.
    gripper.start(close=False)
    end = _poll_to_end(gripper)[-1]
    assert not end.object_held and end.opening_m == pytest.approx(0.085)


def test_stop_holds_the_position_reported_at_the_stop(connected):
    gripper, fake = connected
    gripper.start(close=False)
    for _ in range(3):
        assert gripper.state().moving
    assert 0 < fake.position < 100
    gripper.stop()
    stop_command = fake.commands[-1]
    held = int(stop_command.split()[2])
    assert stop_command == f"SET POS {held} SPE 255 FOR 128 GTO 1"
    assert 0 < held < 100
    # The position GET POS reported just before the SET was the one requested.
    assert fake.commands[-2] == "GET POS"
    end = _poll_to_end(gripper)[-1]
    assert not end.moving and end.fault == ""
    assert end.opening_m == pytest.approx(_opening(held))
    assert fake.position == held


def test_a_fault_stops_the_motion_and_is_reported_with_its_code(connected):
    gripper, fake = connected
    gripper.start(close=True)
    gripper.state()
    fake.flt = 0x0E
    state = gripper.state()
    assert not state.moving
    assert state.fault == "fault 14 (0x0E): overcurrent triggered"
    assert state.motion.error == state.fault


def test_a_reset_gripper_is_reported_not_active(connected):
    gripper, fake = connected
    fake.sta = 0
    state = gripper.state()
    assert not state.moving and "not active (STA 0)" in state.fault


def test_connection_refused_is_one_error_within_the_timeout():
    with socket.socket() as taken:   # bound but not listening: a connect is refused, and no one else can listen there
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        gripper = RobotiqGripper("127.0.0.1", port, timeout_s=SHORT_TIMEOUT_S)
        t0 = time.monotonic()
        with pytest.raises(CompservoError, match=rf"127\.0\.0\.1:{port}: cannot connect: Connection refused") as info:
            gripper.connect()
        assert time.monotonic() - t0 < SHORT_TIMEOUT_S
    assert "\n" not in str(info.value)
    with pytest.raises(CompservoError, match="not connected"):
        gripper.state()


@pytest.mark.parametrize("mode", ["drop", "half"])
def test_a_connection_dropped_mid_move_raises_naming_it(connected, mode):
    gripper, fake = connected
    gripper.start(close=True)
    assert gripper.state().moving
    fake.mode = mode
    with pytest.raises(CompservoError) as info:
        gripper.state()
    message = str(info.value)
    assert f"127.0.0.1:{fake.port}" in message and "'GET FLT'" in message
    assert "closed by the gripper's server" in message and "\n" not in message
    # The connection is gone, and the client says so rather than reading from a dead socket.
    with pytest.raises(CompservoError, match="not connected; call connect"):
        gripper.opening_m()


def test_a_server_that_never_answers_raises_within_the_timeout(make_fake):
    fake = make_fake(active=True)
    fake.mode = "silent"
    gripper = RobotiqGripper("127.0.0.1", fake.port, timeout_s=SHORT_TIMEOUT_S)
    t0 = time.monotonic()
    with pytest.raises(CompservoError,
                       match=rf"127\.0\.0\.1:{fake.port}: 'GET STA': no answer within {SHORT_TIMEOUT_S:g} s"):
        gripper.connect()
    assert SHORT_TIMEOUT_S <= time.monotonic() - t0 < SHORT_TIMEOUT_S + 0.5


def test_a_server_that_stops_answering_mid_move_raises_within_the_timeout(connected):
    gripper, fake = connected
    gripper.start(close=True)
    fake.mode = "silent"
    t0 = time.monotonic()
    with pytest.raises(CompservoError, match="no answer within"):
        gripper.state()
    assert time.monotonic() - t0 < SHORT_TIMEOUT_S + 0.5


@pytest.mark.parametrize("reply, call, expected", [
    ("ack", "state", r"'GET FLT': malformed answer 'ack', expected 'FLT <integer>'"),
    ("POS open", "opening_m", r"'GET POS': malformed answer 'POS open'"),
    ("?", "start", r"'SET POS 255 SPE 255 FOR 128 GTO 1': answered '\?' instead of 'ack'"),
])
def test_a_malformed_answer_raises_naming_the_command(connected, reply, call, expected):
    gripper, fake = connected
    fake.reply_override = reply
    with pytest.raises(CompservoError, match=rf"127\.0\.0\.1:{fake.port}: {expected}"):
        if call == "start":
            gripper.start(close=True)
        else:
            getattr(gripper, call)()


def test_an_answer_without_a_newline_is_malformed_not_a_hang(connected):
    gripper, fake = connected
    fake.reply_override = "x" * 200   # the handler adds one newline, after far more than any answer's length
    with pytest.raises(CompservoError, match="answer longer than 64 bytes"):
        gripper.opening_m()


@pytest.mark.parametrize("kwargs, expected", [
    ({"timeout_s": 0}, "timeout must be positive"),
    ({"closed_count": 300}, "closed_count must be 0..255"),
    ({"open_count": 200, "closed_count": 100}, "open_count .200. must be below closed_count .100."),
])
def test_bad_arguments_are_refused(kwargs, expected):
    with pytest.raises(CompservoError, match=expected):
        RobotiqGripper("127.0.0.1", **kwargs)
