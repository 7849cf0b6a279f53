"""Banks on first use: recorded once, topped up when short, recorded again when the code that records them (the
scripted expert, the recorder, the simulator) or the realism profile changed."""
from __future__ import annotations

import shutil

import pytest

from executive.evaluation import banks, recording
from skills.memory import Bank

pytestmark = pytest.mark.slow


def test_a_bank_on_first_use_is_recorded_once_and_again_after_the_expert_changed(tmp_path, monkeypatch, caplog):
    folder = tmp_path / "bank"
    banks.bank_on_first_use(folder, "shape_sort", "iiwa", 1, 0)
    first = Bank.open(folder)
    assert len(first) == 1 and first.info()["expert"] == recording.recording_digest()
    stamp = first.path("demo_0000").stat().st_mtime_ns
    banks.bank_on_first_use(folder, "shape_sort", "iiwa", 1, 0)           # nothing to do: the same file
    assert Bank.open(folder).path("demo_0000").stat().st_mtime_ns == stamp
    banks.bank_on_first_use(folder, "shape_sort", "iiwa", 2, 0)           # one more asked for: topped up
    assert Bank.open(folder).ids == ["demo_0000", "demo_0001"]
    assert Bank.open(folder).path("demo_0000").stat().st_mtime_ns == stamp

    monkeypatch.setattr(banks, "recording_digest", lambda: "another-expert")
    with caplog.at_level("WARNING"):
        banks.bank_on_first_use(folder, "shape_sort", "iiwa", 1, 0)
    again = Bank.open(folder)
    assert "another version of the scripted expert or the simulator" in caplog.text
    assert again.ids == ["demo_0000"] and again.info()["recorded"] == 1


def test_the_recording_digest_follows_the_expert_code(monkeypatch):
    before = recording.recording_digest()
    monkeypatch.setattr(recording.inspect, "getsource", lambda obj: "changed " + repr(obj))
    assert recording.recording_digest() != before


def test_the_recording_digest_follows_the_simulator_and_the_robots_files(tmp_path, monkeypatch):
    """A change to the scene, the camera or a robot's file (not the expert's) changes the demos too."""
    copy = tmp_path / "robots"
    shutil.copytree(recording.ROBOTS, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(recording, "ROBOTS", copy)
    before = recording.recording_digest()
    assert before == recording.recording_digest()
    for changed in ("sim/camera.py", "data/iiwa.yaml"):
        (copy / changed).write_text((copy / changed).read_text() + "\n# changed\n")
        assert recording.recording_digest() != before
        before = recording.recording_digest()
    (copy / "real" / "arm.py").write_text("# the real cell records nothing in the simulator\n")
    assert recording.recording_digest() == before


def test_a_bank_on_first_use_is_recorded_again_when_its_profile_changed(tmp_path, monkeypatch, caplog):
    folder = tmp_path / "bank"
    banks.bank_on_first_use(folder, "shape_sort", "iiwa", 1, 0, realism="ideal")
    stamp = Bank.open(folder).path("demo_0000").stat().st_mtime_ns
    banks.bank_on_first_use(folder, "shape_sort", "iiwa", 1, 0, realism="ideal")
    assert Bank.open(folder).path("demo_0000").stat().st_mtime_ns == stamp
    # ideal's numbers as they might have been before a change (another key): that world's bank is recorded again.
    monkeypatch.setattr(banks, "bank_realism", lambda profile: {"name": profile.name, "key": "another-key"})
    with caplog.at_level("WARNING"):
        banks.bank_on_first_use(folder, "shape_sort", "iiwa", 1, 0, realism="ideal")
    assert "another version of realism profile 'ideal'" in caplog.text
    assert Bank.open(folder).path("demo_0000").stat().st_mtime_ns != stamp
