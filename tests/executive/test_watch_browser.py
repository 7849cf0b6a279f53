"""The page in a real browser (headless Chromium over the DevTools protocol): a live run's nodes change colour as
the tree ticks, the page survives the run's end and a reconnect, and a replay's slider moves the statuses.
Screenshots go to the test's folder."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest

from executive.watch.btlog import read_btlog
from robots.protocol import CONTROL_PERIOD_S
from chromium_page import Page, missing

pytestmark = [pytest.mark.slow, pytest.mark.skipif(bool(missing()), reason=missing() or "")]
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _start(argv: list[str], pattern: str, env=None) -> tuple[subprocess.Popen, str]:
    """A compservo process and the page address it printed (stderr for run, stdout for view)."""
    p = subprocess.Popen([sys.executable, "-m", "executive.cli", *argv], cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    stream = p.stderr if argv[0] == "run" else p.stdout
    end = time.monotonic() + 120
    while time.monotonic() < end:
        line = stream.readline()
        m = re.search(pattern, line)
        if m:
            return p, m.group(1)
        if not line and p.poll() is not None:
            break
    p.kill()
    raise AssertionError(f"no address from {argv}: {p.stderr.read()[-2000:]}")


def test_a_live_run_and_its_replay_in_chromium(small_bank, tmp_path):
    log = tmp_path / "live.btlog"
    run, url = _start(["run", "shape_sort", "--bank", str(small_bank), "--seed", "0", "--view", "--btlog", str(log),
                       "--btlog-images", "--linger", "30", "--json"], r"view page at (\S+)")
    page = Page()
    try:
        page.goto(url)
        page.wait_for("document.querySelectorAll('g.node').length === 5")   # the renderer's five boxes
        page.wait_for("/run ended/.test(document.getElementById('state').textContent)", timeout=180)
        page.screenshot(tmp_path / "live_end.png")
        fills = page.js("window.compservoHistory")
        assert len({tuple(sorted(f.items())) for f in fills}) >= 3, fills     # nodes changed colour as it ran
        # RUNNING (amber) and SUCCESS (green) both shown on the ServoPart box at some point.
        servo = page.js("[...document.querySelectorAll('g.node')].find(g => /ServoPart/.test(g.textContent))"
                        ".dataset.uid")
        assert {"#ffd54f", "#81c784"} <= {f[servo] for f in fills}
        assert "SUCCESS" in page.js("document.getElementById('state').textContent")
        plan = page.js("document.getElementById('plan').textContent")
        assert "demo_" in plan and "cost" in plan
        # A reconnect (a reload) gets the whole present state again, after the run ended.
        page.goto(url)
        page.wait_for("document.querySelectorAll('g.node').length === 5")
        page.wait_for("/run ended/.test(document.getElementById('state').textContent)")
        assert page.statuses()[int(servo)] == 2
    finally:
        run.kill()
        run.wait()
    # The replay of that run's log: the slider steps through the ticks.
    view, url = _start(["view", str(log), "--linger", "60"], r"(http://\S+)")
    try:
        last_tick = round(read_btlog(log).transitions[-1][0] / (CONTROL_PERIOD_S * 1e6))
        page.goto(url + "?frame=0")
        page.wait_for("document.getElementById('timeline').style.display === 'block'")
        first = page.statuses()
        assert set(first.values()) <= {0, 1, 2}
        assert page.js("Number(document.getElementById('slider').max)") == last_tick     # one frame per tick
        page.slide("s.max")
        last = page.statuses()
        assert last != first and 2 in last.values()
        page.screenshot(tmp_path / "replay.png")
        assert "episode" not in page.js("document.getElementById('slidertext').textContent")  # no JSON beside
        # The wrist image the run kept nearest before that moment (run --btlog-images).
        page.wait_for("document.getElementById('wrist').complete && document.getElementById('wrist').naturalWidth > 0")
        kept = sorted((tmp_path / "live.images").glob("*.jpg"))
        assert len(kept) >= 10 and page.js("document.getElementById('wrist').dataset.name") == kept[-1].name
    finally:
        view.kill()
        view.wait()
    # A log BehaviorTree.CPP wrote (wall-clock times: one frame per timestamp), of a tree with 32 nodes.
    from watch_reference import MODELS, REF, missing as no_reference
    if no_reference():
        page.close()
        pytest.skip(f"BT.CPP's own log not tried: {no_reference()}")
    ref_log = tmp_path / "btcpp.btlog"
    subprocess.run([str(REF), str(MODELS), os.path.join(REPO, "trees", "sort_all.xml"), "--btlog", str(ref_log),
                    "--ticks", "30", "--period-ms", "2", "--running", "2"], check=True, capture_output=True)
    view, url = _start(["view", str(ref_log), "--linger", "60"], r"(http://\S+)")
    try:
        page.goto(url)
        page.wait_for("document.getElementById('timeline').style.display === 'block'")
        assert len(page.statuses()) == 28                          # every node but the SubTree calls is drawn
        page.slide("3")
        early = page.statuses()
        page.slide("s.max")
        assert page.statuses() != early
        page.screenshot(tmp_path / "btcpp_replay.png")
    finally:
        page.close()
        view.kill()
        view.wait()
