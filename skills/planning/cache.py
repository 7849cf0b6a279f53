"""Edge-weight cache: similarity scores of frame pairs, kept in an HDF5 file beside the bank.

A pair is keyed by the similarity's `key()` (its name and parameters, an encoder's hash included), a hash of the
code that computes similarities (`code_digest`), and content hashes of the two frames (the query's RGB; the
candidate's RGB and mask), so a cached score is only reused for exactly the same inputs: adding demos computes only
the pairs that involve them, and a changed parameter, a changed similarity code or a re-recorded demo is simply a
miss. Writes are atomic (temp file + rename).
"""
from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import h5py
import numpy as np

from robots.atomic import write_atomic
from robots.errors import CompservoError


# The code every similarity's scores depend on: the vision package and the camera geometry it lifts with.
_SIMILARITY_CODE = (Path(__file__).resolve().parent.parent / "vision",
                    Path(__file__).resolve().parent.parent.parent / "robots" / "camera.py")


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """A short hash of the similarity code's source files: edges computed by other code are not reused."""
    h = hashlib.sha1()
    for root in _SIMILARITY_CODE:
        for f in sorted(root.rglob("*.py")) if root.is_dir() else [root]:
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def frame_hash(rgb: np.ndarray, mask: np.ndarray | None = None) -> str:
    h = hashlib.sha1(np.ascontiguousarray(rgb).tobytes())
    if mask is not None:
        h.update(np.packbits(np.ascontiguousarray(mask, dtype=bool)).tobytes())
    return h.hexdigest()[:16]


class EdgeCache:
    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path is not None else None
        self._scores: dict[str, float] = {}
        self._dirty = False
        self.hits = self.misses = 0
        if self.path is not None and self.path.exists():
            self._load()

    def _load(self) -> None:
        try:
            with h5py.File(self.path, "r") as f:
                keys = [k.decode() if isinstance(k, bytes) else k for k in f["keys"][()]]
                self._scores = dict(zip(keys, f["scores"][()].tolist()))
        except (OSError, KeyError, ValueError):
            # A damaged cache is only lost work: start over rather than fail the planner.
            self._scores = {}

    @staticmethod
    def pair_key(similarity_key: str, query_hash: str, candidate_hash: str) -> str:
        return f"{similarity_key}|{query_hash}|{candidate_hash}"

    def get(self, key: str) -> float | None:
        v = self._scores.get(key)
        if v is None:
            self.misses += 1
        else:
            self.hits += 1
        return v

    def put(self, key: str, score: float) -> None:
        self._scores[key] = float(score)
        self._dirty = True

    def __len__(self) -> int:
        return len(self._scores)

    def save(self) -> None:
        if self.path is None or not self._dirty:
            return
        keys = list(self._scores)

        def write(tmp: Path) -> None:
            with h5py.File(tmp, "w") as f:
                f.create_dataset("keys", data=np.array(keys, dtype=h5py.string_dtype()))
                f.create_dataset("scores", data=np.array([self._scores[k] for k in keys], dtype=np.float64))
        try:
            write_atomic(self.path, write)
        except OSError as e:
            raise CompservoError(f"could not write the edge cache {self.path}: {e}") from None
        self._dirty = False


class FeatureCache:
    """Keypoint features of demo frames (pixel positions and descriptors) in an HDF5 file beside the bank.

    Every plan of every run describes the same part starts again (FS's object prior: masked SIFT, ~10 ms a frame);
    this keeps them. Keys are the caller's: the describing method's key, `code_digest()` and the frame's content
    hash, so that, as with edges, any change to the inputs or the code is a miss. Writes are atomic.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._items: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
        self._dirty = False
        if self.path.exists():
            try:
                with h5py.File(self.path, "r") as f:
                    keys = [k.decode() if isinstance(k, bytes) else k for k in f["keys"][()]]
                    ends = np.cumsum(f["counts"][()])
                    pts, desc, has = f["points"][()], f["descriptors"][()], f["has_descriptors"][()]
                for key, end, n, h in zip(keys, ends, np.diff(ends, prepend=0), has):
                    self._items[key] = (pts[end - n:end], desc[end - n:end] if h else None)
            except (OSError, KeyError, ValueError):
                self._items = {}          # a damaged cache is only lost work

    def get(self, key: str) -> tuple[np.ndarray, np.ndarray | None] | None:
        return self._items.get(key)

    def put(self, key: str, points: np.ndarray, descriptors: np.ndarray | None) -> None:
        self._items[key] = (np.asarray(points, dtype=np.float32).reshape(-1, 2), descriptors)
        self._dirty = True

    def __len__(self) -> int:
        return len(self._items)

    def save(self) -> None:
        if not self._dirty:
            return
        keys = list(self._items)
        pts = [self._items[k][0] for k in keys]
        desc = [self._items[k][1] if self._items[k][1] is not None else np.zeros((len(p), 128), np.float32)
                for k, p in zip(keys, pts)]

        def write(tmp: Path) -> None:
            with h5py.File(tmp, "w") as f:
                f.create_dataset("keys", data=np.array(keys, dtype=h5py.string_dtype()))
                f.create_dataset("counts", data=np.array([len(p) for p in pts], dtype=np.int64))
                f.create_dataset("points", data=np.concatenate(pts) if pts else np.zeros((0, 2), np.float32))
                f.create_dataset("descriptors", data=np.concatenate(desc).astype(np.float32) if desc
                                 else np.zeros((0, 128), np.float32))
                f.create_dataset("has_descriptors", data=np.array([self._items[k][1] is not None for k in keys]))
        try:
            write_atomic(self.path, write)
        except OSError as e:
            raise CompservoError(f"could not write the feature cache {self.path}: {e}") from None
        self._dirty = False
