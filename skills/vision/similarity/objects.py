"""Objects: does the query show the demo's object standing on the table, wherever it lies?

The demo frame's masked object and every object standing on the query's table are described from depth
(`skills/vision/candidates.py`: metric area, height above the plane, silhouette, rg chromaticity), and the score
is the best query candidate's match, `score_candidate`, in [0, 1]. Nothing here looks at texture, so a plain
shape on a plain table scores as a wood-grain one does, where keypoints find no features on it (score 0 for a
shape on the table and for a sorted one alike: `bench/goal_reached.py --realism plain`).

What "standing on the table" leaves out is what makes it a goal test: a shape dropped into its hole is inside the
sorter's component, and one placed on pick and place's surface stands on it, one component with it; neither is a
candidate that looks like the shape. A view without depth (nearer than the camera's minimum range) or with no
object on the table scores 0 for every demo frame. It does not localise: where the object lies does not count, so
it says what is on the table, not which demo starts nearest (the graph's edges are fs's or keypoints').
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robots.camera import CameraFrame
from skills.vision.candidates import CandidateConfig, demo_object, object_candidates, rank_candidates
from skills.vision.similarity.base import check_inputs


class ObjectSimilarity:
    """The demo object's best depth candidate in the query, scored by `candidates.score_candidate`."""

    name = "objects"

    def __init__(self, config: CandidateConfig = CandidateConfig(), seed: int = 0):
        self.config, self.seed = config, int(seed)

    def key(self) -> str:
        c = self.config
        return (f"objects(silhouette={c.silhouette_scale:g},area={c.area_scale:g},height={c.height_scale:g},"
                f"colour={c.colour_scale:g},weights={','.join(f'{w:g}' for w in c.weights)},seed={self.seed})")

    def score(self, query: CameraFrame, candidates: Sequence[CameraFrame], masks: Sequence[np.ndarray]) -> np.ndarray:
        check_inputs(query, candidates, masks, self.name)
        out = np.zeros(len(candidates))
        live = object_candidates(query, self.seed, self.config)
        if not live:
            return out
        for i, (frame, mask) in enumerate(zip(candidates, masks)):
            demo = demo_object(frame, mask, self.seed, self.config)
            if demo is not None:
                out[i] = rank_candidates(demo, live, self.config)[0].score
        return out
