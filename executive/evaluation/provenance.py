"""Where a result came from and where it goes: the commit that produced it (and whether the checkout had
uncommitted changes), the machine it ran on, and docs/results/, where result files are written."""
from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path


REPO = Path(__file__).resolve().parents[2]
RESULTS_DIR = REPO / "docs" / "results"


def provenance() -> dict:
    """The commit that produced a result, and whether the code had uncommitted changes."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                                check=True).stdout.strip()
        # Result files under docs/ are what runs write; only changes to anything else make the code dirty.
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs"],
                                    cwd=REPO, capture_output=True, text=True, check=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        return {"commit": "unknown", "dirty": None}
    return {"commit": commit, "dirty": dirty}


# What does not make results: the docs (results included), the tests, CI, and the report that only reads result files.
NOT_RESULT_CODE = ("docs", "tests", ".ci", "README.md", ".gitignore", "executive/evaluation/report.py",
                   "executive/evaluation/results.py", "executive/evaluation/figures.py")


def code_changes(a: str, b: str, repo: Path = REPO) -> list[str] | None:
    """The files that make results and differ between commits `a` and `b` ([] for the same code), or None where git
    cannot tell (a commit it does not have, no git)."""
    try:
        out = subprocess.run(["git", "diff", "--name-only", a, b, "--", ".", *(f":!{p}" for p in NOT_RESULT_CODE)],
                             cwd=repo, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.split()


def machine() -> dict:
    """The CPU, core count, Python and platform a figure was measured on."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform()}
