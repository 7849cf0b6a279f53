"""Every verb of the README's command table runs: once each, with the smallest arguments that exercise it (a small
bank, one trial, one episode), checking the exit status and the keys of its JSON. A verb in the table without a
call here fails `test_every_verb_in_the_readme_has_a_smoke_call`."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from executive.cli import main
from flowcontrol_recording import write_recording

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

# README row key (the verb and the flags that choose it) -> (argv with {bank}/{tmp}/{recording} filled in, the
# exit status, the keys its JSON must hold).
CALLS = {
    "run": (["run", "shape_sort", "--bank", "{bank}", "--seed", "1003", "--max-ticks", "40", "--btlog",
             "{tmp}/run.btlog", "--view", "--linger", "0", "--json"], 0,
            {"success", "failure_reason", "ticks", "plans", "parts", "stages", "realism"}),
    "tree": (["tree", "sort_all", "--render", "{tmp}/tree.svg", "--json"], 0, {"tree", "inputs", "nodes", "rendered"}),
    "tree --models": (["tree", "--models", "{tmp}/models.xml", "--json"], 0, {"models"}),
    "eval --task": (["eval", "--task", "shape_sort", "--bank", "{bank}", "--demos", "3", "--episodes", "1",
                     "--workers", "1", "--btlogs", "1", "--out", "{tmp}/eval", "--json"], 0, {"points"}),
    "eval --preset": (["eval", "--preset", "faults", "--episodes", "1", "--workers", "1", "--out", "{tmp}/faults",
                       "--json"], 0, {"points"}),
    "bench episode": (["bench", "episode", "--episodes", "1", "--json"], 0,
                      {"median_episode_wall_seconds_one_core", "shares", "success_rate", "commit"}),
    "bench episode --view": (["bench", "episode", "--view", "--episodes", "1", "--out", "{tmp}/watch.json", "--json"],
                             0, {"watch_ms_per_tick", "same_episodes", "ticks", "commit"}),
    "view": (["view", "{repo}/docs/examples/shape_sort_seed1000.btlog", "--linger", "0", "--json"], 0,
             {"url", "frames", "nodes", "plans"}),
    "bench realism": (["bench", "realism", "--trials", "1", "--out", "{tmp}/realism.json", "--json"], 0,
                      {"rows", "base_profile", "commit"}),
    "calibrate": (["calibrate", "--robot", "ur3", "--poses", "12", "--json"], 0,
                  {"calibration", "position_error_mm", "commit"}),
    "realism show": (["realism", "show", "harsh", "--json"], 0, {"name", "file", "key", "sections"}),
    "record": (["record", "shape_sort", "--demos", "1", "--out", "{tmp}/recorded", "--json"], 0,
               {"bank", "recorded", "attempted", "bytes_per_demo", "seconds_per_demo", "summary"}),
    "calibrate --robot ur3-real": (["calibrate", "--robot", "ur3-real", "--host", "127.0.0.1", "--poses", "12"], 2,
                                   set()),
    "doctor": (["doctor", "--robot", "iiwa", "--json"], 0, {"robot", "checks"}),
    "teleop record": (["teleop", "record", "shape_sort", "--robot", "iiwa", "--scripted", "--out",
                       "{tmp}/by_hand", "--json"], 0, {"bank", "demo", "frames", "keyframes"}),
    "bank info": (["bank", "info", "{bank}", "--json"], 0, {"demos", "robots", "tasks", "parts_per_partition"}),
    "bank validate": (["bank", "validate", "{bank}", "--json"], 0, {"bank", "demos", "valid", "errors"}),
    "bank import": (["bank", "import", "{recording}", "--out", "{tmp}/imported", "--target-object", "trapeze",
                     "--robot", "iiwa", "--json"], 0, {"bank", "demo_id", "keyframes", "usable_partitions"}),
    "bank mask": (["bank", "mask", "{bank}", "--demo", "demo_0000", "--sheet", "{tmp}/sheet.png", "--json"], 0,
                  {"bank", "demo", "sheet"}),
    "expert": (["expert", "shape_sort", "--episodes", "1", "--json"], 0, {"success_rate", "failures"}),
    "servo-check": (["servo-check", "--trials", "1", "--iterations", "5", "--calibrate", "--search", "tracking",
                     "--json"], 0, {"converged_rate", "median_position_error_mm", "median_yaw_error_deg",
                                    "calibration_error", "search", "commit"}),
    "bench servo": (["bench", "servo", "--trials", "1", "--preset", "fast", "--episodes", "1", "--episode-seed", "1001",
                     "--search", "tracking", "--json"], 0, {"presets", "episodes", "search", "commit"}),
    "graph": (["graph", "{bank}", "--render", "{tmp}/graph.png", "--json"], 0, {"layers", "edges", "plan", "cache"}),
    "train-encoder": (["train-encoder", "{bank}", "--steps", "2", "--json"], 0, {"bank", "encoder"}),
    "bench selection": (["bench", "selection", "--bank", "{bank}", "--queries", "1", "--json"], 0,
                        {"median_position_error_mm", "random_median_position_error_mm", "similarity"}),
    "bench plan": (["bench", "plan", "--queries", "1", "--synthetic", "20", "--json"], 0,
                   {"edge_build_seconds_20x3", "replan_ms_20x3"}),
}


def readme_rows() -> list[str]:
    """The command of each row of the README's verb table, as the key its smoke call is filed under: the verb's
    words, and the flag (with its value, when it has one) that picks a separate row."""
    keys = []
    for row in re.findall(r"^\| `compservo ([^`]*)`", (REPO / "README.md").read_text(), re.M):
        tokens = row.replace("\\|", "|").split()
        key = []
        for i, t in enumerate(tokens):
            if re.fullmatch(r"[a-z][a-z-]*", t):
                key.append(t)
            elif t.startswith("--") and not key[-1].startswith("--"):
                key.append(t)
                value = tokens[i + 1] if i + 1 < len(tokens) else ""
                if re.fullmatch(r"[a-z][a-z0-9-]*", value):
                    key.append(value)
                break
            else:
                break
        keys.append(" ".join(key))
    return keys


def test_every_verb_in_the_readme_has_a_smoke_call():
    rows = readme_rows()
    assert len(rows) >= 20
    assert sorted(set(rows) - set(CALLS)) == [], "README verbs without a smoke call"
    assert sorted(set(CALLS) - set(rows)) == [], "smoke calls of verbs the README does not document"


@pytest.fixture(scope="module")
def bank(small_bank, tmp_path_factory) -> Path:
    """A copy of the 3-demo test bank: some verbs write beside its demos (edge cache, encoder, masks)."""
    copy = tmp_path_factory.mktemp("verbs") / "bank"
    shutil.copytree(small_bank, copy)
    return copy


@pytest.mark.parametrize("verb", sorted(CALLS))
def test_the_verb_runs(verb, bank, tmp_path, make_demo, capsys, monkeypatch):
    argv, status, keys = CALLS[verb]
    if "{recording}" in " ".join(argv):
        write_recording(tmp_path / "recording", make_demo(size=48, per_frame=True))
    # A preset writes docs/results/NAME_WORLD.json: here into the test's folder, not the shipped figures.
    monkeypatch.setattr("executive.evaluation.presets.RESULTS_DIR", tmp_path)
    args = [a.format(bank=bank, tmp=tmp_path, recording=tmp_path / "recording", repo=REPO) for a in argv]
    assert main(args) == status, capsys.readouterr().err[-2000:]
    out, err = capsys.readouterr()
    if status == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("compservo: error: ")
        return
    payload = json.loads(out.strip().splitlines()[-1])
    assert keys <= set(payload), sorted(keys - set(payload))
    if verb == "bench servo":       # the episode's servo steps were timed, one figure per step
        e = payload["episodes"]
        assert e["episodes"] == 1 and e["compute"]["n"] > 0 and e["compute"]["median_ms"] > 0, e
        assert sum(k["n"] for k in e["by_prior"].values()) == e["compute"]["n"], e
        assert payload["search"] == "tracking" and "warm" in e["by_prior"], e   # later frames start from the last fit
    if verb == "servo-check":
        assert payload["search"] == "tracking", payload
    if verb == "bench episode":     # every episode renders, steps, plans, servos and fits: none of these is 0 %
        assert all(payload["shares"][k] > 0 for k in ("render", "physics", "flow", "fit", "planning", "setup")), payload
        named = sum(v for k, v in payload["shares"].items() if k != "other")
        assert named < 1 and abs(named + payload["shares"]["other"] - 1) < 1e-9, payload   # the buckets fit in the episode


def test_a_closed_stdout_ends_quietly():
    """`compservo ... | head`: the reader has gone before the verb prints (the pipe is closed while the command
    still imports); no traceback, exit 0."""
    p = subprocess.Popen([sys.executable, "-m", "executive.cli", "realism", "show", "realistic"], cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_train_encoder_help_states_the_training_default(capsys):
    from skills.vision.similarity.training import TrainConfig
    with pytest.raises(SystemExit):
        main(["train-encoder", "--help"])
    assert f"the training's {TrainConfig.steps}," in " ".join(capsys.readouterr().out.split())
