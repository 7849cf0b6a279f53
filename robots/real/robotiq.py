"""The Robotiq 2F-85 gripper on the real cell, driven through the Robotiq URCap's socket server on the UR controller.

The URCap (Robotiq's "Gripper" URCap for PolyScope) runs a TCP server, port 63352 by default, that speaks plain ASCII
lines. What this module relies on:

- `SET VAR VALUE\\n`, where several `VAR VALUE` pairs may follow one SET and take effect in order, is answered `ack\\n`.
- `GET VAR\\n` is answered `VAR VALUE\\n` with an integer value.
- Variables: ACT (1 activates, 0 resets), ATR (1 starts an automatic release), GTO (1: go to the requested position),
  POS (the requested position when set, the measured finger position when read; 0..255, 0 open, 255 closed),
  SPE and FOR (speed and force, 0..255), STA (0 reset, 1 activating, 3 active), PRE (the position request the
  gripper has taken), OBJ (0 moving, 1 stopped by an object while opening, 2 stopped by an object while closing,
  3 at the requested position without an object), FLT (fault code, 0 none).
- The 2F-85 strokes 85 mm; counts map linearly onto it between the open and closed counts (calibration arguments,
  because a given gripper's fingers meet a little short of 255).

Motions are non-blocking, as the Robot protocol's are: `start()` sends one SET and returns; `state()` polls. The
gripper takes a new request a moment after the ack, and until then OBJ still describes the last motion; `state()`
therefore calls a motion running until PRE echoes the request. Every socket failure, timeout or malformed answer
raises CompservoError naming host:port and the command, and drops the connection: a late answer to a timed-out
command must never be read as the answer to the next one.
"""
from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from typing import NoReturn

from robots.errors import CompservoError
from robots.protocol import MotionState

DEFAULT_PORT = 63352
DEFAULT_TIMEOUT_S = 2.0
MAX_OPENING_M = 0.085
POLL_S = 0.02            # between status polls while waiting for activation
_MAX_LINE = 64           # bytes; the longest real answer is about 8 ("POS 255\n"), so more is a wrong server

# Robotiq's gFLT codes (2F-85 manual, fault status), in short.
FAULTS = {
    0x05: "action delayed: activation must complete first",
    0x07: "the activation bit must be set before an action",
    0x08: "maximum operating temperature exceeded: wait for it to cool down",
    0x09: "no communication for at least 1 s",
    0x0A: "under minimum operating voltage",
    0x0B: "automatic release in progress",
    0x0C: "internal fault",
    0x0D: "activation fault: check that nothing blocks the fingers",
    0x0E: "overcurrent triggered",
    0x0F: "automatic release completed",
}


def fault_text(code: int) -> str:
    """One line for a non-zero FLT code: the code, in decimal and hex as the manual lists it, and its meaning."""
    return f"fault {code} (0x{code:02X}): {FAULTS.get(code, 'unknown fault code')}"


@dataclass(frozen=True)
class GripperState:
    """One poll of the gripper."""
    moving: bool
    object_held: bool    # the fingers stopped on an object while closing
    opening_m: float     # metres between the finger pads, from the measured position
    fault: str = ""      # empty when none; else the fault code and what it means

    @property
    def motion(self) -> MotionState:
        """The state as the Robot protocol reports a gripper motion (a fault is its error)."""
        return MotionState(moving=self.moving, error=self.fault)


class RobotiqGripper:
    """A Robotiq 2F-85 through the URCap socket server at host:port.

    `open_count` and `closed_count` are the POS counts at which this gripper is fully open (85 mm) and closed (0 mm);
    `start()` requests them, and openings are interpolated linearly between them. `timeout_s` bounds every socket
    operation and, unless `connect()` is given its own, the activation.
    """

    max_opening_m = MAX_OPENING_M

    def __init__(self, host: str, port: int = DEFAULT_PORT, timeout_s: float = DEFAULT_TIMEOUT_S,
                 open_count: int = 0, closed_count: int = 255, speed: int = 255, force: int = 128):
        if timeout_s <= 0:
            raise CompservoError(f"gripper timeout must be positive, got {timeout_s} s")
        for name, value in (("open_count", open_count), ("closed_count", closed_count), ("speed", speed),
                            ("force", force)):
            if not 0 <= value <= 255:
                raise CompservoError(f"gripper {name} must be 0..255, got {value}")
        if open_count >= closed_count:
            raise CompservoError(f"gripper open_count ({open_count}) must be below closed_count ({closed_count})")
        self.host, self.port, self.timeout_s = host, port, timeout_s
        self.open_count, self.closed_count = open_count, closed_count
        self.speed, self.force = speed, force
        self._sock: socket.socket | None = None
        self._buffer = b""
        self._requested: int | None = None     # the last POS sent, which PRE must echo before OBJ means it
        self._request_deadline = 0.0           # by when the gripper must have taken it

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    # --- connection -------------------------------------------------------------------------------------------------

    def connect(self, activation_timeout_s: float | None = None) -> None:
        """Open the connection and, unless the gripper is active (STA 3), reset and activate it and wait for STA 3.

        A real 2F-85 takes a few seconds to activate (it strokes its fingers to find its limits); pass a longer
        `activation_timeout_s` than the per-command timeout when it starts from reset."""
        self.close()
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
            # Commands are a few bytes each and every one waits for its answer: do not let Nagle hold them back.
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError as e:
            self._sock = None
            raise CompservoError(f"Robotiq gripper at {self.address}: cannot connect: {_reason(e)} "
                                 f"(is the UR controller on, and the Robotiq URCap installed?)") from None
        self._buffer = b""
        self._requested = None
        status = self._get("STA")
        if status != 3:
            try:
                self._activate(status, self.timeout_s if activation_timeout_s is None else activation_timeout_s)
            except CompservoError:
                self.close()   # connected but inactive is no state to leave a caller in
                raise

    def _activate(self, status: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        if status != 1:   # activating already: a reset would only start it over
            # Activation needs ACT to rise from 0, which also clears a latched fault (so one may still show during
            # the reset); ATR 0 ends any auto-release.
            self._set(ACT=0, ATR=0)
            self._wait_status(0, deadline, timeout_s, "reset", faults_fail=False)
            self._set(ACT=1)
        self._wait_status(3, deadline, timeout_s, "activate", faults_fail=True)

    def _wait_status(self, wanted: int, deadline: float, timeout_s: float, what: str, faults_fail: bool) -> None:
        while True:
            status = self._get("STA")
            if faults_fail and (fault := self._get("FLT")):
                raise CompservoError(f"Robotiq gripper at {self.address}: cannot {what}: {fault_text(fault)}")
            if status == wanted:
                return
            if time.monotonic() >= deadline:
                raise CompservoError(f"Robotiq gripper at {self.address}: did not {what} within {timeout_s:g} s "
                                     f"(STA {status}, wanted {wanted})")
            time.sleep(POLL_S)

    def close(self) -> None:
        """Close the connection (again is harmless). The gripper keeps its grip: the URCap does not reset it."""
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def __enter__(self) -> RobotiqGripper:
        if self._sock is None:
            self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- motion -----------------------------------------------------------------------------------------------------

    def start(self, close: bool) -> None:
        """Start closing (until the fingers meet or stop on an object) or opening; returns at once."""
        self._go_to(self.closed_count if close else self.open_count)

    def stop(self) -> None:
        """Hold where the fingers are now: request the position they report."""
        self._go_to(self._get("POS"))

    def _go_to(self, count: int) -> None:
        count = min(max(count, 0), 255)
        # One line, GTO last: the request, speed and force are in place when the motion starts.
        self._set(POS=count, SPE=self.speed, FOR=self.force, GTO=1)
        self._requested = count
        self._request_deadline = time.monotonic() + self.timeout_s

    def state(self) -> GripperState:
        """Poll the gripper: is the last started motion running, did it stop on an object, where are the fingers."""
        fault_code, status = self._get("FLT"), self._get("STA")
        echoed, detection, position = self._get("PRE"), self._get("OBJ"), self._get("POS")
        opening = self._opening(position)
        fault = ""
        if fault_code:
            fault = fault_text(fault_code)
        elif status != 3:
            fault = f"not active (STA {status}): it was reset; connect() again to activate it"
        elif self._requested is not None and echoed != self._requested:
            if time.monotonic() < self._request_deadline:
                # Not yet taken: OBJ still describes the previous motion, so this one has not even begun.
                return GripperState(moving=True, object_held=False, opening_m=opening)
            fault = (f"the gripper did not take the request POS {self._requested} within {self.timeout_s:g} s "
                     f"(PRE {echoed})")
        if fault:
            return GripperState(moving=False, object_held=False, opening_m=opening, fault=fault)
        return GripperState(moving=detection == 0, object_held=detection == 2, opening_m=opening)

    def opening_m(self) -> float:
        """Metres between the finger pads now, from the measured position."""
        return self._opening(self._get("POS"))

    def _opening(self, count: int) -> float:
        fraction = (self.closed_count - count) / (self.closed_count - self.open_count)
        return self.max_opening_m * min(max(fraction, 0.0), 1.0)

    # --- the line protocol ------------------------------------------------------------------------------------------

    def _get(self, name: str) -> int:
        command = f"GET {name}"
        answer = self._command(command)
        parts = answer.split()
        if len(parts) != 2 or parts[0] != name or not parts[1].lstrip("-").isdigit():
            self._fail(command, f"malformed answer {answer!r}, expected '{name} <integer>'")
        return int(parts[1])

    def _set(self, **values: int) -> None:
        command = "SET " + " ".join(f"{name} {int(value)}" for name, value in values.items())
        answer = self._command(command)
        if answer != "ack":
            self._fail(command, f"answered {answer!r} instead of 'ack'")

    def _command(self, command: str) -> str:
        """Send one line and read one line back, within timeout_s overall."""
        if self._sock is None:
            raise CompservoError(f"Robotiq gripper at {self.address}: not connected; call connect() first")
        deadline = time.monotonic() + self.timeout_s
        try:
            self._sock.settimeout(self.timeout_s)   # the last command's recv left its remaining time here
            self._sock.sendall(command.encode("ascii") + b"\n")
            while b"\n" not in self._buffer[:_MAX_LINE + 1]:
                if len(self._buffer) > _MAX_LINE:
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError
                self._sock.settimeout(remaining)
                chunk = self._sock.recv(256)
                if not chunk:
                    self._fail(command, "the connection was closed by the gripper's server")
                self._buffer += chunk
        except TimeoutError:
            self._fail(command, f"no answer within {self.timeout_s:g} s")
        except OSError as e:
            self._fail(command, f"connection lost: {_reason(e)}")
        line, newline, rest = self._buffer.partition(b"\n")
        if not newline or len(line) > _MAX_LINE:
            self._fail(command, f"answer longer than {_MAX_LINE} bytes: {line[:_MAX_LINE]!r}...")
        self._buffer = rest
        try:
            return line.decode("ascii").strip()
        except UnicodeDecodeError:
            self._fail(command, f"malformed answer {line!r}, not ASCII")

    def _fail(self, command: str, what: str) -> NoReturn:
        # The stream may hold half an answer or a late one: never read on from it.
        self.close()
        raise CompservoError(f"Robotiq gripper at {self.address}: {command!r}: {what}") from None


def _reason(error: OSError) -> str:
    if isinstance(error, TimeoutError):
        return "timed out"
    return error.strerror or type(error).__name__
