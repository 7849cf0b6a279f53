"""Similarity between a query frame and demo frames: one interface (`base.Similarity`), four functions, made by
name: `fs` (flow-based, fs.py), `keypoints` (HLOC-style, keypoints.py), `vinn` (a self-supervised encoder,
embedding.py; encoder.py and training.py) and `objects` (the demo's object among what stands on the query's table,
from depth: objects.py, for goal tests)."""
from __future__ import annotations

from robots.errors import CompservoError
from skills.vision.similarity.base import Similarity
from skills.vision.similarity.fs import FlowSimilarity
from skills.vision.similarity.keypoints import KeypointSimilarity
from skills.vision.similarity.objects import ObjectSimilarity


SIMILARITIES = ("fs", "keypoints", "vinn", "objects")


def make_similarity(name: str, **kwargs) -> Similarity:
    """A similarity function by name: "fs", "keypoints", "vinn" (needs encoder=path) or "objects"."""
    if name == "fs":
        return FlowSimilarity(**kwargs)
    if name == "keypoints":
        return KeypointSimilarity(**kwargs)
    if name == "objects":
        return ObjectSimilarity(**kwargs)
    if name == "vinn":
        # Imported here: it loads PyTorch (seconds), which neither fs nor keypoints needs.
        from skills.vision.similarity.embedding import EmbeddingSimilarity
        return EmbeddingSimilarity(**kwargs)
    raise CompservoError(f"unknown similarity '{name}'; choose one of: {', '.join(SIMILARITIES)}")
