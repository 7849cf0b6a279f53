"""RESULTS.md from result files: intervals, verdicts, the claims table, provenance checks, figures."""
import json

import pytest

from executive.evaluation.stats import wilson_ci
from executive.evaluation.report import NOTES_MARKER, claims, compare, goals, pooled, write_results_md
from executive.evaluation.results import check_provenance, load_results
from robots.errors import CompservoError


def _point(label: str, wins: int, n: int = 20, **params) -> dict:
    stages = {"position_rate": 1.0, "grasp_rate": 1.0, "orientation_rate": 1.0}
    return {"label": label, **params, "episodes": n, "successes": wins, "success_rate": wins / n,
            "ci95": wilson_ci(wins, n), **stages, **{k.replace("rate", "ci95"): [0.8, 1.0] for k in stages},
            "failure_reasons": {"part failed": n - wins} if wins < n else {}}


def _e1(world_wins: dict) -> dict:
    pts = [_point(f"e1|iiwa|{arm}|fs|demos={n}", world_wins[arm](n), arm=arm, robot="iiwa", similarity="fs", demos=n)
           for arm in ("FlowControl", "1-P", "2-P", "3-P", "3-P + recovery") for n in (1, 5, 10, 15, 20)]
    pts.append(_point("e1|ur3|3-P|fs|demos=10", 18, arm="3-P", robot="ur3", similarity="fs", demos=10))
    return {"preset": "e1", "commit": "abc123", "dirty": False, "realism": "x", "episodes_per_point": 20,
            "points": pts}


def _write(folder, name, data):
    (folder / f"{name}.json").write_text(json.dumps(data))


@pytest.fixture
def results_dir(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    # ideal: 3-P clearly above 2-P above 1-P above FlowControl; realistic: all the same (ties everywhere)
    _write(folder, "e1_ideal", _e1({"FlowControl": lambda n: 4, "1-P": lambda n: 8, "2-P": lambda n: 13,
                                    "3-P": lambda n: 6 if n == 1 else 20, "3-P + recovery": lambda n: 20}))
    _write(folder, "e1_realistic", _e1({a: (lambda n: 15) for a in ("FlowControl", "1-P", "2-P", "3-P",
                                                                    "3-P + recovery")}))
    e2 = [_point(f"e2|{c}|{t}", w, condition=c, target=t) for c, w in (("one_shape", 14), ("both_no_goal", 4),
                                                                      ("both_goal", 19)) for t in ("trapeze", "oval")]
    _write(folder, "e2_realistic", {"preset": "e2", "commit": "abc123", "dirty": False, "points": e2})
    return folder


def test_verdicts_come_from_the_intervals():
    hi, lo = pooled([_point("a", 19)]), pooled([_point("b", 5)])
    assert compare(hi, lo) == "held" and compare(lo, hi) == "not held"
    assert compare(pooled([_point("c", 12)]), pooled([_point("d", 10)])) == "tie"
    both = pooled([_point("a", 19), _point("b", 5)])
    assert (both["successes"], both["episodes"]) == (24, 40) and both["ci95"] == wilson_ci(24, 40)


def test_claims_table_has_a_row_per_claim_and_world(results_dir):
    rows = {(r["claim"].split(" (")[0], r["world"]): r for r in claims(load_results(results_dir))}
    assert rows[("3-P > 2-P > 1-P", "ideal")]["verdict"] == "held"
    assert rows[("more demos help", "ideal")]["verdict"] == "held"
    assert rows[("every arm > FlowControl", "ideal")]["verdict"] == "held"
    assert {rows[(c, "realistic")]["verdict"] for c in ("3-P > 2-P > 1-P", "more demos help",
                                                       "every arm > FlowControl")} == {"tie"}
    assert rows[("goal conditioning helps", "realistic")]["verdict"] == "held"
    assert "38/40" in rows[("goal conditioning helps", "realistic")]["evidence"]


def test_the_iiwa_goal_is_lower_under_harsh_only(results_dir):
    """e1's 3-P at 10 demos: ≥ 90 % in every world but harsh, ≥ 70 % there (15/20 = 75 % meets only harsh's)."""
    _write(results_dir, "e1_harsh", _e1({a: (lambda n: 15) for a in ("FlowControl", "1-P", "2-P", "3-P",
                                                                     "3-P + recovery")}))
    rows = {(r["goal"], r["world"]): r for r in goals(load_results(results_dir))}
    assert rows[("the paper's method, 3-P, 10 demos, iiwa ≥ 70 %", "harsh")]["met"]
    assert not rows[("the paper's method, 3-P, 10 demos, iiwa ≥ 90 %", "realistic")]["met"]
    assert ("the paper's method, 3-P, 10 demos, iiwa ≥ 90 %", "harsh") not in rows


def test_results_md_shows_worlds_side_by_side_with_intervals_and_keeps_notes(results_dir):
    md = results_dir.parent / "RESULTS.md"
    md.write_text("old tables\n" + NOTES_MARKER + "\nmy notes\n")
    write_results_md(md, results_dir)
    text = md.read_text()
    assert "| 20 | 20 [8–42] | 40 [22–61] | 65 [43–82] | 100 [84–100] | 100 [84–100] |" in text     # ideal e1 row
    assert "| realistic | trapeze & oval | ✓ | 95 [76–99] | 95 [76–99] | 95 [84–99] | 70/85/78 |" in text
    assert "| goal-conditioned e2 ≥ 90 % | realistic | 38/40 95 [84–99] | yes | no |" in text
    assert "commit abc123" in text and text.endswith("\nmy notes\n") and "old tables" not in text
    for fig in ("e1.png", "e1_ur3.png", "e2.png"):
        assert (results_dir / fig).stat().st_size > 5000


def test_result_files_of_different_or_dirty_commits_are_refused(results_dir):
    data = json.loads((results_dir / "e2_realistic.json").read_text())
    _write(results_dir, "e2_realistic", data | {"commit": "def456"})
    with pytest.raises(CompservoError, match=r"come from 2 commits .*def456: e2_realistic.json.*allow-mixed"):
        write_results_md(results_dir.parent / "R.md", results_dir)
    assert "abc123" in check_provenance(load_results(results_dir), allow_mixed=True)
    _write(results_dir, "e2_realistic", data | {"dirty": True})
    with pytest.raises(CompservoError, match="e2_realistic.json came from a tree with uncommitted changes"):
        check_provenance(load_results(results_dir))


def _git(repo, *args) -> str:
    import subprocess
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_result_files_of_commits_with_the_same_code_go_together(results_dir, tmp_path):
    """Commits that differ only in docs and tests made the same results; a change to the code that runs is refused
    (and named), unless mixing is asked for."""
    repo = tmp_path / "repo"
    (repo / "skills").mkdir(parents=True)
    (repo / "docs").mkdir()
    _git(repo, "init", "-q")
    (repo / "skills" / "servo.py").write_text("GAIN = 1\n")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-qm", "a")
    first = _git(repo, "rev-parse", "HEAD")
    (repo / "docs" / "NOTES.md").write_text("a figure\n")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-qm", "docs only")
    docs_only = _git(repo, "rev-parse", "HEAD")
    (repo / "skills" / "servo.py").write_text("GAIN = 2\n")
    _git(repo, "commit", "-qam", "behaviour")
    changed = _git(repo, "rev-parse", "HEAD")

    def with_commits(e2_commit):
        results = load_results(results_dir)
        for r in results.values():
            r["commit"] = first
        results[("e2", "realistic")]["commit"] = e2_commit
        return results

    same = check_provenance(with_commits(docs_only), repo=repo)
    assert f"commits {first[:10]}, {docs_only[:10]}, whose code is the same" in same
    with pytest.raises(CompservoError, match=r"come from 2 commits .*their code differs in skills/servo\.py"):
        check_provenance(with_commits(changed), repo=repo)
    mixed = check_provenance(with_commits(changed), allow_mixed=True, repo=repo)
    assert f"{changed[:10]} (e2_realistic.json)" in mixed and "skills/servo.py" in mixed
