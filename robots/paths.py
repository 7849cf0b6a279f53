"""Where data lives: $COMPSERVO_HOME (default ~/.cache/compservo), and the robot model packages."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from robots.errors import CompservoError


def home_dir() -> Path:
    return Path(os.environ.get("COMPSERVO_HOME", Path.home() / ".cache" / "compservo")).expanduser()


def cache_dir(*parts: str) -> Path:
    d = home_dir().joinpath("cache", *parts)
    d.mkdir(parents=True, exist_ok=True)
    return d


def model_root(source: str) -> Path:
    """Folder that the data file's model path is relative to."""
    if source == "pybullet_data":
        import pybullet_data
        return Path(pybullet_data.getDataPath())
    if source == "example-robot-data":
        # The wheel installs its data under <site-packages>/cmeel.prefix/share/example-robot-data.
        for entry in map(Path, sys.path):
            candidate = entry / "cmeel.prefix" / "share" / "example-robot-data"
            if candidate.is_dir():
                return candidate
        raise CompservoError("example-robot-data is not installed (pip install example-robot-data)")
    raise CompservoError(f"unknown model source '{source}' (expected pybullet_data or example-robot-data)")
