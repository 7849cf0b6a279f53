"""`.btlog` files as BehaviorTree.CPP 4.10's FileLogger2 writes them (what Groot2's log replay opens).

Layout (src/loggers/bt_file_logger_v2.cpp): 18 bytes "BTCPP4-FileLogger2", u8 protocol = 1, i32 LE length N, N
bytes of tree XML (WriteTreeToXML with `_uid`, `_fullpath` and the node models), i64 LE first timestamp (us since
the epoch), then 9-byte transitions: u48 LE us since the first timestamp, u16 LE uid, u8 status (0-4, IDLE
included). No footer. Timestamps here are the robot's clock (simulated time in the simulator), so a replay shows
the run's own time; the first timestamp is the robot's time at the first tick.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from robots.errors import CompservoError
from executive.watch.statuses import Snapshot, transition_bytes

MAGIC = b"BTCPP4-FileLogger2"
PROTOCOL = 1


class BtlogError(CompservoError):
    """A file that is not a complete BT.CPP FileLogger2 log; the message names the file and the byte offset."""


IMAGE_PERIOD_US = 500_000


def images_dir(path: str | Path) -> Path:
    """Where a log's wrist images go (FILE.images/, one JPEG per IMAGE_PERIOD_US of robot time, named by it)."""
    return Path(path).with_suffix(".images")


class BtlogWriter:
    """A watcher that writes the run's transitions to `path` (.btlog), flushed every tick; with `images`, the
    robot's last wrist image too, every half second of robot time, for a replay in the browser."""

    def __init__(self, path: str | Path, images: bool = False):
        self.path = Path(path)
        if self.path.suffix != ".btlog":
            raise CompservoError(f"{self.path}: a FileLogger2 log's name ends in .btlog (Groot2 opens only those)")
        self._file = None
        self.transitions = 0
        self.images = images
        self._image_due = 0
        self._robot = None

    def open(self, watch) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.images:
            self._robot = watch.robot
            images_dir(self.path).mkdir(exist_ok=True)
        xml = watch.layout.xml.encode()
        self._file = open(self.path, "wb")
        self._file.write(MAGIC + bytes([PROTOCOL]) + struct.pack("<i", len(xml)) + xml +
                         struct.pack("<q", round(watch.t0 * 1e6)))

    def tick(self, snapshot: Snapshot) -> None:
        if self._robot is not None and snapshot.t_us >= self._image_due:
            last = getattr(self._robot, "last_measured_rgb", None)
            rgb = last() if last is not None else None
            if rgb is not None:
                import cv2
                self._image_due = snapshot.t_us + IMAGE_PERIOD_US
                cv2.imwrite(str(images_dir(self.path) / f"{snapshot.t_us:012d}.jpg"), rgb[..., ::-1],
                            [cv2.IMWRITE_JPEG_QUALITY, 90])
        if snapshot.changes:
            self._file.write(b"".join(transition_bytes(snapshot.t_us, uid, s) for uid, s in snapshot.changes))
            self._file.flush()          # a run that dies leaves a log of what it did
            self.transitions += len(snapshot.changes)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


@dataclass
class Btlog:
    xml: str
    first_timestamp_us: int
    transitions: list[tuple[int, int, int]]         # (us since the first timestamp, uid, raw status)


def read_btlog(path: str | Path) -> Btlog:
    """Read a .btlog; BtlogError naming the file and byte offset where it is truncated or not a FileLogger2 log."""
    path = Path(path)
    try:
        b = path.read_bytes()
    except OSError as e:
        raise CompservoError(f"{path}: cannot read ({e.strerror})") from None

    def need(offset: int, size: int, what: str) -> None:
        if len(b) < offset + size:
            raise BtlogError(f"{path}: truncated at byte {len(b)}: {what} needs bytes {offset}-{offset + size - 1}")

    need(0, len(MAGIC), "the FileLogger2 magic")
    if b[:len(MAGIC)] != MAGIC:
        raise BtlogError(f"{path}: not a BehaviorTree.CPP FileLogger2 log at byte 0 (starts {b[:len(MAGIC)]!r}, "
                         f"expected {MAGIC.decode()})")
    need(18, 5, "the protocol and XML length")
    if b[18] != PROTOCOL:
        raise BtlogError(f"{path}: unknown FileLogger2 protocol {b[18]} at byte 18 (expected {PROTOCOL})")
    (n,) = struct.unpack_from("<i", b, 19)
    if n <= 0:
        raise BtlogError(f"{path}: XML length {n} at byte 19 is not positive")
    need(23, n, "the tree XML")
    try:
        xml = b[23:23 + n].decode()
    except UnicodeDecodeError as e:
        raise BtlogError(f"{path}: the tree XML is not UTF-8 at byte {23 + e.start}") from None
    need(23 + n, 8, "the first timestamp")
    (t0,) = struct.unpack_from("<q", b, 23 + n)
    body = 31 + n
    tail = (len(b) - body) % 9
    if tail:
        raise BtlogError(f"{path}: truncated at byte {len(b)}: {tail} bytes of a 9-byte transition starting at "
                         f"byte {len(b) - tail}")
    rec = []
    for off in range(body, len(b), 9):
        uid, status = struct.unpack_from("<HB", b, off + 6)
        if status > 4:
            raise BtlogError(f"{path}: status {status} at byte {off + 8} is not a BT.CPP NodeStatus (0-4)")
        rec.append((int.from_bytes(b[off:off + 6], "little"), uid, status))
    return Btlog(xml, t0, rec)
