"""The objects similarity: a plain shape seen on the table wherever it lies, distractors and a bare table not."""

from __future__ import annotations

import numpy as np
import pytest

from rgbd_scene import K, render

from robots.camera import CameraFrame
from robots.sim.shapes import ellipse_outline, trapeze_outline
from skills.vision.candidates import CandidateConfig
from skills.vision.similarity import make_similarity

BLUE = (60, 110, 200)
TRAPEZE = {"outline": trapeze_outline(), "height": 0.03, "xy": (0.0, 0.0), "yaw": 0.5, "rgb": BLUE}
OVAL = {"outline": ellipse_outline(), "height": 0.03, "xy": (0.05, 0.04), "yaw": 0.2, "rgb": (200, 80, 60)}
BOX = {"size": (0.045, 0.032, 0.03), "xy": (-0.06, 0.03), "yaw": 0.3, "rgb": BLUE}


@pytest.fixture(scope="module")
def demos():
    """Two demo frames with their masks: the trapeze alone, the oval alone."""
    trapeze, (m_trapeze,) = render([TRAPEZE], seed=1)
    oval, (m_oval,) = render([OVAL], seed=2)
    return [trapeze, oval], [m_trapeze, m_oval]


def test_each_demo_object_is_seen_wherever_it_lies_and_only_it(demos):
    """The trapeze moved and turned beside a blue box, another exposure: the trapeze's demo scores as its object,
    the oval's (absent) below the candidates' minimum score."""
    live, _ = render([{**TRAPEZE, "xy": (0.02, -0.03), "yaw": -1.2}, BOX], seed=3, exposure=0.8)
    scores = make_similarity("objects").score(live, *demos)
    assert scores.shape == (2,)
    assert scores[0] >= CandidateConfig().min_score > scores[1], scores


def test_a_bare_table_or_a_view_without_depth_scores_zero(demos):
    bare, _ = render([], seed=4)
    blind, _ = render([TRAPEZE], seed=5)
    blind = CameraFrame(blind.rgb, np.zeros_like(blind.depth), K)
    sim = make_similarity("objects")
    assert np.array_equal(sim.score(bare, *demos), [0.0, 0.0])
    assert np.array_equal(sim.score(blind, *demos), [0.0, 0.0])


def test_the_key_names_the_scales():
    sim = make_similarity("objects", config=CandidateConfig(colour_scale=0.05))
    assert sim.name == "objects" and "colour=0.05" in sim.key() and sim.key() != make_similarity("objects").key()
