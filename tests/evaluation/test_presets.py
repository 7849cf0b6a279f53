"""Presets run with a chosen alignment search: every arm gets it, and the figures go beside the default's."""
import json

from executive.evaluation import presets


def test_a_search_is_set_on_every_arm_and_written_beside_the_default(monkeypatch, tmp_path):
    ran = {}

    def sweep(specs, out, **kwargs):
        ran["specs"], ran["out"] = specs, out
        return []

    monkeypatch.setattr(presets, "eval_bank", lambda name, *a: tmp_path / name)   # no demos recorded
    monkeypatch.setattr(presets, "run_sweep", sweep)
    monkeypatch.setattr(presets, "summarise", lambda rows: [])
    monkeypatch.setattr(presets, "write_outputs", lambda *a, **k: None)
    monkeypatch.setattr(presets, "RESULTS_DIR", tmp_path / "results")
    monkeypatch.setattr(presets, "home_dir", lambda: tmp_path)
    result = presets.run_preset("e1", episodes=1, realism="harsh", search="tracking")
    default = presets.PRESETS["e1"](1, "harsh")
    assert [s.label for s in ran["specs"]] == [s.label for s in default]         # the same points, the same seeds
    assert all(s.alignment == d.alignment + (("search", "tracking"),) for s, d in zip(ran["specs"], default))
    assert ran["out"] == tmp_path / "eval" / "e1_harsh_tracking"                 # its episodes resume apart
    path = presets.result_path("e1", "harsh", "tracking")
    assert path == tmp_path / "results" / "search_tracking" / "e1_harsh.json"
    assert json.loads(path.read_text())["search"] == result["search"] == "tracking"
    assert presets.result_path("e1", "harsh") == tmp_path / "results" / "e1_harsh.json"
