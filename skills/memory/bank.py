"""A bank is a folder of demo files demo_0000.h5, demo_0001.h5, ... (demo id = file stem).

An optional bank.json next to them records how the bank was made (e.g. demos recorded vs attempted).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

import statistics

from robots.atomic import fsync_path, temp_file_in, write_json_atomic
from skills.memory.checks import check_demo
from skills.memory.demo_file import read_demo, read_header, validate_demo_file, write_demo, write_h5
from skills.memory.errors import BankError
from skills.memory.parts import PARTITIONS, partition_names
from skills.memory.schema import Demonstration


__all__ = ["Bank", "read_demo", "write_demo", "validate_demo_file"]

INFO_FILE = "bank.json"
CACHE_FILE = "graph_cache.h5"         # the demonstration graph's edge weights (skills/planning/cache.py)
FEATURE_CACHE_FILE = "feature_cache.h5"  # FS's prior features of the demo frames (skills/planning/cache.py)
ENCODER_FILE = "encoder.pt"           # the VINN similarity's encoder, trained on the bank (skills/vision/similarity)
ENCODER_META_FILE = "encoder.json"    # its architecture and training record
_DEMO_FILE = re.compile(r"^demo_(\d{4,})\.h5$")


def demo_id_for(number: int) -> str:
    return f"demo_{number:04d}"


class Bank:
    """A folder of demonstrations; Bank(folder) for a possibly new bank, Bank.open(folder) for an existing one."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    @classmethod
    def open(cls, folder: str | Path) -> Bank:
        """An existing bank that holds at least one demo."""
        bank = cls(folder)
        if not bank.folder.is_dir():
            raise BankError(f"bank folder {bank.folder} does not exist; record one with `compservo record ...`")
        if not bank.ids:
            raise BankError(
                f"bank folder {bank.folder} holds no demo files (demo_NNNN.h5); record some with `compservo record ...`"
            )
        return bank

    # ---------------------------------------------------------------------------------- listing

    def _numbers(self) -> list[int]:
        if not self.folder.is_dir():
            return []
        found = (_DEMO_FILE.match(p.name) for p in self.folder.iterdir())
        return sorted(int(m.group(1)) for m in found if m)

    @property
    def ids(self) -> list[str]:
        """Demo ids in numeric order (temp files and other files are ignored)."""
        return [demo_id_for(n) for n in self._numbers()]

    def path(self, demo_id: str) -> Path:
        return self.folder / f"{demo_id}.h5"

    def __len__(self) -> int:
        return len(self._numbers())

    def __contains__(self, demo_id: object) -> bool:
        if not isinstance(demo_id, str) or not _DEMO_FILE.match(f"{demo_id}.h5"):
            return False
        return self.path(demo_id).is_file()

    def __iter__(self) -> Iterator[tuple[str, Demonstration]]:
        """(demo_id, demo) pairs in id order, loaded lazily one at a time."""
        for demo_id in self.ids:
            yield demo_id, self.load(demo_id)

    # ---------------------------------------------------------------------------------- reading

    def load(self, demo_id: str) -> Demonstration:
        if demo_id not in self:
            ids = self.ids
            shown = ", ".join(ids[:5]) + (", ..." if len(ids) > 5 else "")
            raise BankError(f"bank {self.folder} has no demo {demo_id!r} (it holds {len(ids)}: {shown or 'none'})")
        return read_demo(self.path(demo_id))

    def validate(self) -> list[tuple[str, bool, str]]:
        """(demo_id, ok, message) for every demo file; message is "ok" or the BankError text."""
        results = []
        for demo_id in self.ids:
            try:
                validate_demo_file(self.path(demo_id))
                results.append((demo_id, True, "ok"))
            except BankError as e:
                results.append((demo_id, False, str(e)))
        return results

    def info(self) -> dict | None:
        """Contents of bank.json, or None if the bank has none."""
        path = self.folder / INFO_FILE
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise BankError(f"{path}: not readable JSON ({e}); delete it or rewrite it with write_info") from e
        if not isinstance(data, dict):
            raise BankError(f"{path}: must hold a JSON object, got {type(data).__name__}")
        return data

    def summary(self) -> dict:
        """Counts for `compservo bank info`; reads file attributes only, never images."""
        headers, unreadable = {}, {}
        for demo_id in self.ids:
            try:
                headers[demo_id] = read_header(self.path(demo_id))
            except BankError as e:
                unreadable[demo_id] = str(e)
        kf_counts = [len(h.keyframe_names) for h in headers.values()]
        sizes = [h.bytes for h in headers.values()]
        parts = {}
        for p in PARTITIONS:
            n = 0
            for demo_id, h in headers.items():
                try:
                    n += len(partition_names(h.keyframe_names, h.task, demo_id, p))
                except BankError:
                    pass  # a demo that cannot be cut this way contributes no parts
            parts[p] = n
        out: dict = {
            "folder": str(self.folder),
            "demos": len(headers),
            "robots": sorted({h.robot for h in headers.values()}),
            "tasks": sorted({h.task for h in headers.values()}),
            "target_objects": sorted({h.target_object for h in headers.values()}),
            "keyframes_per_demo": (
                {"min": min(kf_counts), "median": statistics.median(kf_counts), "max": max(kf_counts)}
                if kf_counts else None
            ),
            "parts_per_partition": parts,
            "bytes_total": sum(sizes),
            "bytes_per_demo_median": statistics.median(sizes) if sizes else 0,
            "expert_attempts_total": sum(h.attempts for h in headers.values()),
            "unreadable": unreadable,
        }
        info = self.info()
        if info is not None:
            for key in ("recorded", "attempted", "realism"):
                if key in info:
                    out[key] = info[key]
        return out

    # ---------------------------------------------------------------------------------- writing

    def add(self, demo: Demonstration) -> str:
        """Write demo under the next free id and return that id.

        The file is written to a temp name and then hard-linked to its final name, which fails instead of
        overwriting if another writer took the id meanwhile; we then try the next id.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        check_demo(demo, str(self.folder / "demo_<new>.h5"))
        try:
            with temp_file_in(self.folder, ".h5") as tmp:
                write_h5(tmp, demo)
                fsync_path(tmp)
                number = (self._numbers() or [-1])[-1] + 1
                while True:
                    try:
                        os.link(tmp, self.path(demo_id_for(number)))
                        break
                    except FileExistsError:
                        number += 1
                    except OSError:
                        # No hard links on this filesystem: fall back to rename, racy only between writers.
                        if self.path(demo_id_for(number)).exists():
                            number += 1
                            continue
                        os.replace(tmp, self.path(demo_id_for(number)))
                        break
            fsync_path(self.folder)
        except OSError as e:
            raise BankError(f"bank {self.folder}: cannot add demo: {e}") from e
        return demo_id_for(number)

    def write(self, demo_id: str, demo: Demonstration) -> None:
        """Write (or atomically replace) the demo with a given id."""
        if not _DEMO_FILE.match(f"{demo_id}.h5"):
            raise BankError(f"bank {self.folder}: demo id {demo_id!r} must look like demo_0000")
        self.folder.mkdir(parents=True, exist_ok=True)
        write_demo(self.path(demo_id), demo)

    def write_info(self, **fields: object) -> None:
        """Merge fields (e.g. recorded=40, attempted=44) into bank.json, atomically."""
        self.folder.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.folder / INFO_FILE, {**(self.info() or {}), **fields})


def note_recording(bank: Bank, spec, world: dict | None, recorded: int, attempted: int, **about) -> None:
    """Add to bank.json what the new demos were recorded with: the robot's setup (its view fingerprint), the world
    (a realism profile's record; None on the real cell), how many runs it took, and `about` (the expert's code)."""
    prev = bank.info() or {}
    setups = dict(prev.get("robot_setup", {}))
    setups[spec.name] = spec.view_fingerprint()
    info = dict(recorded=prev.get("recorded", 0) + recorded, attempted=prev.get("attempted", 0) + attempted,
                robot_setup=setups, **about)
    if world is not None:
        info["realism"] = world
    bank.write_info(**info)
