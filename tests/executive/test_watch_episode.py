"""Watching an episode changes nothing, and what the watchers write agrees with the episode: the same seed with
and without --groot, --btlog and --view gives the same result apart from wall times; the .btlog is read by
BehaviorTree.CPP's reader (shared/tools) with transitions for every node that ran, at the ticks of the episode's
events; a BT.CPP-written .btlog of the same tree has the same header layout and UIDs."""
from __future__ import annotations

import subprocess

import pytest

from executive.cli import main
from executive.evaluation.episode import EpisodeConfig, run_episode, without_wall_times
from executive.trees import load_tree
from executive.watch.btlog import BtlogWriter, read_btlog
from executive.watch.statuses import FAILURE, RUNNING, SUCCESS
from executive.watch.uids import build_layout, layout_from_xml
from robots.protocol import CONTROL_PERIOD_S
from watch_reference import MODELS, REF, READER, missing, read_btlog_with_tool, same_xml

pytestmark = pytest.mark.slow
TREE = "shape_sort"
SEED = 0


@pytest.fixture(scope="module")
def watched(small_bank, tmp_path_factory):
    """The episode twice: plain, and with all three watchers."""
    from executive.watch.groot import GrootServer
    from executive.watch.view_server import ViewServer
    folder = tmp_path_factory.mktemp("watched")
    plain = run_episode(EpisodeConfig(TREE, bank=small_bank, seed=SEED))
    servers = [GrootServer(_free_pair()), ViewServer(0)]
    try:
        log = folder / "episode.btlog"
        # The log with its wrist images (run --btlog-images): every watcher there is.
        watched = run_episode(EpisodeConfig(TREE, bank=small_bank, seed=SEED),
                              watchers=[*servers, BtlogWriter(log, images=True)])
    finally:
        for s in servers:
            s.shutdown()
    return plain, watched, log


def _free_pair() -> int:
    from test_watch_groot import free_port
    return free_port()


def test_watching_does_not_change_the_episode(watched):
    plain, seen, log = watched
    assert plain["ticks"] > 10 and plain["parts"]
    assert without_wall_times(plain) == without_wall_times(seen)
    assert len(list(log.with_suffix(".images").glob("*.jpg"))) >= plain["ticks"] // 10 - 1


@pytest.mark.skipif(not READER.exists(), reason=f"btlog_read.py not found at {READER}")
def test_the_btlog_is_read_by_btcpps_reader_and_agrees_with_the_events(watched, tmp_path):
    plain, _, log = watched
    theirs = read_btlog_with_tool(log, tmp_path / "header.xml")
    mine = read_btlog(log)
    assert theirs["protocol"] == 1 and theirs["first_timestamp_us"] == mine.first_timestamp_us
    assert [tuple(t) for t in theirs["transitions"]] == mine.transitions
    layout = build_layout(TREE, load_tree(TREE))
    assert same_xml((tmp_path / "header.xml").read_bytes(), layout.xml)
    ran = {uid for _, uid, _ in mine.transitions}
    assert ran == {n.uid for n in layout.nodes}                   # every node of shape_sort runs in this episode
    uid = {n.name: n.uid for n in layout.nodes}
    tick_of = {}
    for t, u, s in mine.transitions:
        tick_of.setdefault((u, s), []).append(round(t / (CONTROL_PERIOD_S * 1e6)))
    # The initial plan is made in tick 0; each part's end is ServoPart's SUCCESS in the tick of its event.
    assert plain["plans"][0]["tick"] in tick_of[(uid["plan_path"], SUCCESS)]
    done = [e["tick"] for e in plain["parts"] if e["event"] == "part_done"]
    assert sorted(set(done)) == sorted(set(tick_of[(uid["servo_part"], SUCCESS)]))
    assert tick_of[(uid["servo_part"], RUNNING)][0] == 0
    final = {"SUCCESS": SUCCESS, "FAILURE": FAILURE}.get(plain["tree_status"])
    assert final is not None and mine.transitions[-1][0] == round((plain["ticks"] - 1) * CONTROL_PERIOD_S * 1e6)
    assert (uid["steps"], final) in {(u, s) for t, u, s in mine.transitions if t == mine.transitions[-1][0]}


@pytest.mark.skipif(bool(missing()), reason=missing() or "")
def test_a_btcpp_written_btlog_of_the_same_tree_has_the_same_layout_and_uids(watched, tmp_path):
    _, _, log = watched
    ref_log = tmp_path / "ref.btlog"
    from executive.trees import resolve_tree_path
    subprocess.run([str(REF), str(MODELS), str(resolve_tree_path(TREE)), "--btlog", str(ref_log), "--ticks", "20",
                    "--period-ms", "1", "--running", "2"], check=True, capture_output=True, timeout=60)
    ours, theirs = log.read_bytes(), ref_log.read_bytes()
    assert ours[:19] == theirs[:19]                                 # magic and protocol
    a, b = read_btlog(log), read_btlog(ref_log)
    assert same_xml(a.xml, b.xml)
    assert layout_from_xml(a.xml).uid_rows() == layout_from_xml(b.xml).uid_rows()
    assert {u for _, u, _ in b.transitions} <= {u for _, u, _ in a.transitions}
    assert (len(ours) - 31 - len(a.xml.encode())) % 9 == 0 == (len(theirs) - 31 - len(b.xml.encode())) % 9


def test_a_truncated_or_foreign_btlog_is_one_line_naming_the_file_and_offset(watched, tmp_path, capsys):
    _, _, log = watched
    data = log.read_bytes()
    cut = tmp_path / "cut.btlog"
    cut.write_bytes(data[:-4])
    foreign = tmp_path / "foreign.btlog"
    foreign.write_bytes(b"PK\x03\x04 not a log at all")
    short = tmp_path / "short.btlog"
    short.write_bytes(data[:100])
    for path, where in ((cut, f"byte {len(data) - 4}"), (foreign, "byte 0"), (short, "byte 100")):
        assert main(["view", str(path), "--linger", "0"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and str(path) in err and where in err, err


def test_the_btlog_writer_needs_the_suffix_groot2_opens(tmp_path):
    from robots.errors import CompservoError
    with pytest.raises(CompservoError, match=r"\.btlog"):
        BtlogWriter(tmp_path / "run.log")
