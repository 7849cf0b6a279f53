"""Fixtures for the vision tests (the scene itself lives in vision_scene.py so tests and the bench can import it)."""

from __future__ import annotations

import pytest

from vision_scene import RenderedPair, render_pair


@pytest.fixture(scope="session")
def rendered_pair(tmp_path_factory) -> RenderedPair:
    return render_pair(tmp_path_factory.mktemp("vision_tex"))
