"""Tree files: the shipped trees load and render; bad files fail naming the file, the node and the port."""
from pathlib import Path

import pytest

from executive.testing import prepare_node
from executive.render import render_tree
from executive.trees import TREES_DIR, TreeError, load_tree, tree_inputs

SHIPPED = sorted(p.stem for p in TREES_DIR.glob("*.xml"))
MULTI_OBJECT = {"sort_all", "pick_and_place_two"}       # trees for scenes of several objects (--objects)


def test_the_four_trees_ship():
    assert {"shape_sort", "pick_and_place", "flowcontrol", "selection_1p"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_tree_loads_and_renders(name, tmp_path):
    root = load_tree(name)
    kinds = {type(n).__name__ for n in root.iterate()}
    assert {"PlanPath", "ServoPart", "Timeout"} <= kinds
    replans = name in ("shape_sort", "pick_and_place", "shape_sort_no_retry", "pick_and_place_no_retry", *MULTI_OBJECT)
    assert ("ReplanAfterPart" in kinds) == replans
    for suffix in (".png", ".svg", ".dot"):
        out = render_tree(root, tmp_path / f"{name}{suffix}")
        assert out.stat().st_size > 200
    assert "digraph" in (tmp_path / f"{name}.dot").read_text()
    assert tree_inputs(TREES_DIR / f"{name}.xml")["task"] in ("shape_sort", "pick_and_place")


def test_inputs_override_the_tree_defaults():
    root = load_tree("shape_sort", inputs={"partition": "2", "similarity": "keypoints", "combiner": "inverted_sum"})
    plan_path = next(n for n in root.iterate() if type(n).__name__ == "PlanPath")
    plan_path.setup()
    assert plan_path.get_input("partition") == 2 and plan_path.get_input("similarity") == "keypoints"
    assert plan_path.get_input("combiner") == "inverted_sum"


@pytest.mark.parametrize("name", ["shape_sort_no_retry", "pick_and_place_no_retry"])
def test_the_papers_method_has_no_recovery(name):
    replan = next(n for n in load_tree(name).iterate() if type(n).__name__ == "ReplanAfterPart")
    assert replan.get_input("retries") == 0 and not replan.get_input("restart_from_home")


def test_an_input_the_tree_does_not_declare_is_rejected():
    with pytest.raises(TreeError, match="has no input colour"):
        load_tree("shape_sort", inputs={"colour": "red"})


def _write(tmp_path, body: str, name="t.xml"):
    p = tmp_path / name
    p.write_text(f'<root BTCPP_format="4" main_tree_to_execute="Main"><BehaviorTree ID="Main">'
                 f'<SubTree ID="T" task="shape_sort"/></BehaviorTree><BehaviorTree ID="T">{body}</BehaviorTree></root>')
    return p


@pytest.mark.parametrize("body, message", [
    ('<Sequence><Teleport name="beam"/></Sequence>', "node <Teleport> 'beam': unknown node"),
    ('<Sequence><ServoPart name="servo"/></Sequence>', "node <ServoPart> 'servo': missing port 'plan'"),
    ('<Sequence><PlanPath name="p" partitions="3" plan="{plan}"/></Sequence>',
     "node <PlanPath> 'p': unknown port 'partitions'"),
    ('<Sequence><PlanPath name="p" partition="three" plan="{plan}"/></Sequence>',
     "node <PlanPath> 'p': port 'partition'='three' is not a valid int"),
    ('<Timeout name="b" msec="many"><ServoPart plan="{plan}"/></Timeout>',
     "node <Timeout> 'b': port 'msec'='many' is not a valid int"),
    ('<ReplanAfterPart name="r" retries="some" plan="{plan}"><ServoPart plan="{plan}"/></ReplanAfterPart>',
     "node <ReplanAfterPart> 'r': port 'retries'='some' is not a valid int"),
])
def test_bad_tree_names_file_node_and_port(tmp_path, body, message):
    path = _write(tmp_path, body)
    with pytest.raises(TreeError) as e:
        load_tree(path)
    assert str(path) in str(e.value) and message in str(e.value)


def test_malformed_and_missing_files(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<root><BehaviorTree ID='T'><Sequence></root>")
    with pytest.raises(TreeError, match=r"bad.xml: malformed XML"):
        load_tree(bad)
    with pytest.raises(TreeError, match=r"nope.xml not found \(shipped trees: .*shape_sort"):
        load_tree(tmp_path / "nope.xml")


def test_a_decorator_with_two_children_is_a_tree_error(tmp_path):
    path = _write(tmp_path, '<Timeout msec="3"><ServoPart plan="{plan}"/><ServoPart plan="{plan}"/></Timeout>')
    with pytest.raises(TreeError, match="exactly 1 child"):
        load_tree(path)


def test_prepare_node_wires_given_ports_and_keeps_defaults():
    from executive.nodes.actions import PlanPath
    node = prepare_node(PlanPath, None, partition=1)
    assert node.get_input("partition") == 1 and node.get_input("similarity") == "fs"


# --- BehaviorTree.CPP and Groot2 -------------------------------------------------------------------------------
def test_the_models_file_is_up_to_date():
    from executive.models import MODELS_FILE, models_xml
    assert MODELS_FILE.read_text() == models_xml(), "run `compservo tree --models` and commit the file"


def _btcpp_check() -> Path | None:
    import os
    import shutil
    # Set BTCPP_CHECK to the checker, have it on PATH, or keep it in the team's tools beside the checkout.
    for candidate in (os.environ.get("BTCPP_CHECK"), shutil.which("btcpp_check"),
                      TREES_DIR.parent.parent / "shared" / "tools" / "btcpp-check" / "btcpp_check"):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    return None


def _run_check(*trees: Path) -> str:
    import subprocess
    from executive.models import MODELS_FILE
    tool = _btcpp_check()
    if tool is None:
        pytest.skip("BehaviorTree.CPP's btcpp_check is not on this machine (set BTCPP_CHECK to its path)")
    done = subprocess.run([str(tool), str(MODELS_FILE), *map(str, trees)], capture_output=True, text=True, timeout=60)
    return done.stdout


def test_behaviortree_cpp_accepts_every_shipped_tree():
    out = _run_check(*sorted(TREES_DIR.glob("*.xml")))
    assert out.count("OK ") == len(SHIPPED) and "FAIL" not in out, out


def groot2_variant(name: str) -> str:
    """A shipped tree as Groot2 saves it: no main_tree_to_execute, descriptions on nodes, the models inline."""
    import xml.etree.ElementTree as ET
    from executive.models import MODELS_FILE
    root = ET.parse(TREES_DIR / f"{name}.xml").getroot()
    del root.attrib["main_tree_to_execute"]
    for bt in root.findall("BehaviorTree"):
        for elem in bt.iter():
            if elem.tag not in ("BehaviorTree", "SubTree"):
                elem.set("_description", f"what {elem.tag} does here")
    ours = root.find("TreeNodesModel")
    ours.extend(list(ET.parse(MODELS_FILE).getroot().find("TreeNodesModel")))
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("name", SHIPPED)
def test_a_tree_as_groot2_saves_it_loads_the_same_and_btcpp_accepts_it(name, tmp_path):
    path = tmp_path / f"{name}_groot2.xml"
    path.write_text(groot2_variant(name))
    assert tree_inputs(path) == tree_inputs(TREES_DIR / f"{name}.xml")
    assert [type(n).__name__ for n in load_tree(path).iterate()] == [type(n).__name__ for n in load_tree(name).iterate()]
    if _btcpp_check() is not None:
        out = _run_check(path)
        assert out.startswith("OK "), out


@pytest.mark.parametrize("body, message", [
    ('<Sequence><PlanPath plan="{plan}" _skipIf="done"/></Sequence>',
     "unsupported BehaviorTree.CPP feature: the scripting attribute _skipIf"),
    ('<Sequence><Script code="x:=1"/></Sequence>', "node <Script> 'Script': unsupported BehaviorTree.CPP feature: the "
                                                   "Script node"),
    ('<Sequence><SubTree ID="Elsewhere" _autoremap="true"/></Sequence>', "_autoremap=\"true\""),
    ('<Sequence><SubTree ID="Elsewhere"/></Sequence>', "calls a tree 'Elsewhere' the file does not define"),
])
def test_unsupported_btcpp_features_are_named(tmp_path, body, message):
    path = _write(tmp_path, body)
    with pytest.raises(TreeError) as e:
        load_tree(path)
    assert str(path) in str(e.value) and message in str(e.value)


def test_inputs_on_the_behaviortree_element_are_refused_with_the_form_to_use(tmp_path):
    old = tmp_path / "old.xml"
    old.write_text('<root BTCPP_format="4" main_tree_to_execute="T"><BehaviorTree ID="T" task="shape_sort" '
                   'partition="3"><PlanPath plan="{plan}"/></BehaviorTree></root>')
    with pytest.raises(TreeError, match=r"has attributes partition, task, which BehaviorTree.CPP does not read; give "
                                        r"the tree's inputs on a <SubTree> call"):
        load_tree(old)


def test_an_input_left_out_of_the_call_takes_the_models_default(tmp_path):
    text = (TREES_DIR / "shape_sort.xml").read_text().replace(' partition="3" similarity', ' similarity')
    path = tmp_path / "t.xml"
    path.write_text(text)
    assert tree_inputs(path)["partition"] == "3"
    plan_path = next(n for n in load_tree(path, inputs={"similarity": "keypoints"}).iterate()
                     if type(n).__name__ == "PlanPath")
    assert plan_path.get_input("partition") == 3 and plan_path.get_input("similarity") == "keypoints"


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_a_groot2_saved_tree_runs_an_episode_to_success(name, tmp_path):
    from executive.evaluation.episode import EpisodeConfig, run_episode
    from executive.testing import bank_for_tests
    path = tmp_path / f"{name}.xml"
    path.write_text(groot2_variant(name))
    task = tree_inputs(path)["task"]
    multi = name in MULTI_OBJECT
    scene = {"objects": ("trapeze", "oval"), "target_object": "all"} if multi else {}
    # The Groot2 path is under test, not the success rate (bench/tree_episodes.py measures that): a scene each tree
    # succeeds on (pick_and_place_two does not place both shapes on every scene: docs/REALISM.md).
    seed = 2 if name == "pick_and_place_two" else 1
    r = run_episode(EpisodeConfig(path, bank=bank_for_tests(task, "iiwa", 3, every_shape=multi), seed=seed,
                                  scene=scene))
    assert r["success"], r["failure_reason"]
    assert all(r["objects"].values()) and len(r["objects"]) == (2 if multi else 1)


def test_btcpp_standard_nodes_wrap_ours_and_btcpp_accepts_the_file(tmp_path):
    path = _write(tmp_path, '''<ReactiveSequence name="top">
        <AlwaysSuccess name="ok"/>
        <RetryUntilSuccessful name="retry" num_attempts="2">
          <Sequence name="plan_and_servo">
            <PlanPath name="plan" plan="{plan}"/>
            <ForceSuccess name="tolerant"><FollowPlan name="follow" plan="{plan}"><ServoPart name="servo" plan="{plan}"/></FollowPlan></ForceSuccess>
            <Repeat name="twice" num_cycles="2"><Gripper name="open" action="open"/></Repeat>
          </Sequence>
        </RetryUntilSuccessful>
      </ReactiveSequence>''')
    kinds = [type(n).__name__ for n in load_tree(path).iterate()]
    assert {"ReactiveSequence", "AlwaysSuccess", "RetryUntilSuccessful", "ForceSuccess", "Repeat"} <= set(kinds)
    if _btcpp_check() is not None:
        out = _run_check(path)
        assert out.startswith("OK "), out


def test_a_btcpp_node_missing_its_required_port_is_named(tmp_path):
    path = _write(tmp_path, '<RetryUntilSuccessful name="retry"><AlwaysSuccess/></RetryUntilSuccessful>')
    with pytest.raises(TreeError, match=r"node <RetryUntilSuccessful> 'retry': missing port 'num_attempts'"):
        load_tree(path)
