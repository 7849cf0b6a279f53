"""FS, the flow-based similarity, on rendered frames of the shape-sort scene."""
import numpy as np
import pytest

from robots.camera import CameraFrame
from robots.errors import CompservoError
from robots.sim.tasks import make_env
from robots.sim.scene_config import yaw_of
from skills.vision.similarity.fs import FlowSimilarity
from skills.planning.cache import FeatureCache
from skills.vision.similarity import make_similarity


@pytest.fixture(scope="module")
def shifted_views():
    """The home view with the shape at growing offsets from the first one: (frames, masks)."""
    env = make_env("shape_sort", "iiwa")
    try:
        env.reset(seed=0)
        T = env.object_pose()
        frames, masks = [], []
        for dx, dyaw in [(0, 0), (0.005, 2), (0.01, 5), (0.02, 10), (0.04, 30), (0.03, 0), (0.03, 90)]:
            env.reset(seed=0, options={"target_pose": (T[0, 3] + dx, T[1, 3] - dx / 2, yaw_of(T) + np.deg2rad(dyaw))})
            r = env.robot.render()
            frames.append(r.frame)
            masks.append(env.foreground_mask(r.segmentation, "target_shape"))
        return frames, masks
    finally:
        env.close()


def test_scores_fall_with_the_offset(shifted_views):
    frames, masks = shifted_views
    s = make_similarity("fs").score(frames[0], frames[:5], masks[:5])
    assert s[0] > 0.95 and s[0] > s[1:].max()
    # 5 mm and 1 cm differ by re-rendering noise only; beyond that the score falls with the offset.
    assert min(s[1], s[2]) > s[3] > s[4], s
    assert np.all((s >= 0) & (s <= 1))


def test_the_prior_lets_the_flow_see_a_turn_far_from_the_demo(shifted_views):
    """3 cm away, turned 90° vs not turned: the prior-started flow tells them apart, DIS from zero does not."""
    frames, masks = shifted_views
    fs = FlowSimilarity()
    assert all(S is not None for S in fs.priors(frames[0], frames[5:7], masks[5:7]))
    t = fs.terms(frames[0], frames[5:7], masks[5:7])
    assert 25 < t["shift"][0] < 45 and 25 < t["shift"][1] < 45         # ~1 px per mm from the home view
    assert t["turn"][1] > 15 > 5 > t["turn"][0]
    d = fs.distances(frames[0], frames[5:7], masks[5:7])
    assert d[1] > d[0] + 5
    blind = FlowSimilarity(prior=False).terms(frames[0], frames[5:7], masks[5:7])
    assert blind["d_mf"].max() < 15          # DIS alone does not follow 3 cm (~30 px): under half of it


def test_split_magnitude_equals_the_mean_for_a_pure_shift(shifted_views):
    frames, masks = shifted_views
    t = FlowSimilarity().terms(frames[0], frames[5:6], masks[5:6])
    assert abs(t["shift"][0] + t["turn"][0] - t["d_mf"][0]) < 0.1 * t["d_mf"][0]
    assert FlowSimilarity(magnitude="mean").key() != FlowSimilarity().key() != FlowSimilarity(prior=False).key()
    with pytest.raises(CompservoError, match="unknown flow magnitude"):
        FlowSimilarity(magnitude="max")


def test_one_fixed_normalisation_makes_sets_comparable(shifted_views):
    frames, masks = shifted_views
    fs = FlowSimilarity()
    together = fs.score(frames[0], frames, masks)
    alone = [fs.score(frames[0], [f], [m])[0] for f, m in zip(frames, masks)]
    np.testing.assert_allclose(together, alone, rtol=1e-9)
    d = fs.distances(frames[0], frames[:2], masks[:2])
    np.testing.assert_allclose(np.exp(-d / fs.scale), together[:2])
    assert fs.score(frames[0], frames, masks).tolist() == together.tolist()     # deterministic


def test_k_weights_the_flow_term(shifted_views):
    frames, masks = shifted_views
    d0 = FlowSimilarity(k=0.0).distances(frames[0], frames[3:4], masks[3:4])
    d1 = FlowSimilarity(k=1.0).distances(frames[0], frames[3:4], masks[3:4])
    assert d1[0] > d0[0]
    assert "k=1" in FlowSimilarity(k=1.0).key() and FlowSimilarity().key() != FlowSimilarity(k=1.0).key()


def test_bad_inputs_are_named(shifted_views):
    frames, masks = shifted_views
    fs = FlowSimilarity()
    with pytest.raises(CompservoError, match="mask 0 is empty"):
        fs.score(frames[0], frames[:1], [np.zeros_like(masks[0])])
    small = CameraFrame(frames[1].rgb[:128], None, None)
    with pytest.raises(CompservoError, match="same size"):
        fs.score(frames[0], [small], [masks[0][:128]])
    with pytest.raises(CompservoError, match="2 candidate frames but 1 masks"):
        fs.score(frames[0], frames[:2], masks[:1])
    with pytest.raises(CompservoError, match="unknown similarity"):
        make_similarity("sift")


def test_the_feature_cache_keeps_the_demo_features_and_changes_no_score(shifted_views, tmp_path, monkeypatch):
    frames, masks = shifted_views
    path = tmp_path / "features.h5"
    plain = FlowSimilarity().score(frames[0], frames[1:], masks[1:])
    first = FlowSimilarity(features=path)
    assert first.score(frames[0], frames[1:], masks[1:]).tolist() == plain.tolist()
    assert path.exists()
    # A second run (a new instance, as every episode builds one) reads them all and describes no demo frame.
    calls = []
    second = FlowSimilarity(features=path)
    describe = second._prior.describe
    monkeypatch.setattr(second._prior, "describe", lambda *a: calls.append(1) or describe(*a))
    assert second.score(frames[0], frames[1:], masks[1:]).tolist() == plain.tolist()
    assert calls == [1]                       # only the live frame's features, never a demo frame's
    assert len(FeatureCache(path)) == len(frames) - 1


def test_a_damaged_feature_cache_is_only_lost_work(shifted_views, tmp_path):
    frames, masks = shifted_views
    path = tmp_path / "features.h5"
    path.write_bytes(b"not an hdf5 file")
    assert len(FeatureCache(path)) == 0
    s = FlowSimilarity(features=path).score(frames[0], frames[:2], masks[:2])
    assert s.tolist() == FlowSimilarity().score(frames[0], frames[:2], masks[:2]).tolist()
    assert len(FeatureCache(path)) == 2       # rewritten whole
