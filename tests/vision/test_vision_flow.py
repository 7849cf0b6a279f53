"""Flow backends: DIS accuracy on a rendered pair against the oracle, direction, statelessness, errors, RAFT guards."""

from __future__ import annotations

import importlib.util
import time

import cv2
import numpy as np
import pytest

from robots.errors import CompservoError
from robots.sim.textures import procedural_texture
from skills.vision.flow import (
    DEFAULT_DIS_PRESET,
    DISFlow,
    FlowBackend,
    OracleFlow,
    RAFTFlow,
    make_flow,
    oracle_flow,
)

from vision_scene import object_epe

HAS_TORCHVISION = importlib.util.find_spec("torchvision") is not None


@pytest.fixture(autouse=True)
def _one_cv_thread():
    # Timings and results are quoted for one thread; restore afterwards so other tests see the default.
    prev = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(prev)


def _K(f: float = 330.0, w: int = 256, h: int = 256) -> np.ndarray:
    return np.array([[f, 0.0, w / 2], [0.0, f, h / 2 - 1], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------------------------------------ rendered pair


def test_rendered_pair_is_a_real_test(rendered_pair):
    """The pair moves the box by several pixels and the oracle explains the live image (guards the EPE test)."""
    pr = rendered_pair
    truth = oracle_flow(pr.demo_depth, pr.K, pr.T_world_cam_demo, pr.K, pr.T_world_cam_live)
    mag = np.linalg.norm(truth[pr.box_mask], axis=-1)
    assert pr.box_mask.sum() > 3000
    assert np.median(mag) > 4.0
    h, w = truth.shape[:2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    warped = cv2.remap(pr.live_rgb, u + truth[..., 0], v + truth[..., 1], cv2.INTER_LINEAR)
    err_oracle = np.abs(warped.astype(float) - pr.demo_rgb).mean(-1)[pr.box_mask]
    err_static = np.abs(pr.live_rgb.astype(float) - pr.demo_rgb).mean(-1)[pr.box_mask]
    assert np.median(err_oracle) < 0.25 * np.median(err_static)


@pytest.mark.parametrize("preset", ["ultrafast", "fast", "medium"])
def test_dis_matches_oracle_on_the_box(rendered_pair, preset, record_property):
    dis = DISFlow(preset)
    dis.flow(rendered_pair.demo_rgb, rendered_pair.live_rgb)  # first call allocates buffers; time the second
    t0 = time.perf_counter()
    f = dis.flow(rendered_pair.demo_rgb, rendered_pair.live_rgb)
    ms = 1000 * (time.perf_counter() - t0)
    epe = object_epe(rendered_pair, f)
    record_property(f"dis_{preset}_median_epe_px", float(np.median(epe)))
    record_property(f"dis_{preset}_ms", ms)
    print(f"DIS {preset}: median EPE {np.median(epe):.3f} px, p90 {np.percentile(epe, 90):.3f} px, {ms:.1f} ms")
    assert f.shape == (256, 256, 2) and f.dtype == np.float32
    assert epe.size > 2000
    assert np.median(epe) <= 0.5
    # A zero flow would be far off: the assertion above is not satisfied trivially.
    assert np.median(object_epe(rendered_pair, np.zeros_like(f))) > 4.0


def test_default_preset_is_the_most_accurate_measured(rendered_pair):
    errs = {p: float(np.median(object_epe(rendered_pair, DISFlow(p).flow(rendered_pair.demo_rgb,
                                                                           rendered_pair.live_rgb))))
            for p in ("ultrafast", "fast", "medium")}
    assert DISFlow().preset == DEFAULT_DIS_PRESET
    assert errs[DEFAULT_DIS_PRESET] == min(errs.values())
    assert errs[DEFAULT_DIS_PRESET] <= 0.2


# ------------------------------------------------------------------------------------------------ DIS behaviour


def _textured(seed: int = 7, size: int = 192) -> np.ndarray:
    return procedural_texture(seed, size, (140, 120, 100), "speckle")


def test_dis_flow_points_from_demo_to_live():
    demo = _textured()
    M = np.float32([[1, 0, 3.0], [0, 1, -2.0]])  # live content = demo content moved by (+3, -2)
    live = cv2.warpAffine(demo, M, (demo.shape[1], demo.shape[0]), borderMode=cv2.BORDER_REFLECT)
    f = DISFlow().flow(demo, live)
    inner = f[20:-20, 20:-20].reshape(-1, 2)
    np.testing.assert_allclose(np.median(inner, axis=0), [3.0, -2.0], atol=0.05)


def test_dis_is_stateless_between_calls():
    a = _textured(1)
    b = cv2.warpAffine(a, np.float32([[1, 0, 2.5], [0, 1, 1.0]]), (a.shape[1], a.shape[0]),
                       borderMode=cv2.BORDER_REFLECT)
    c, d = _textured(2), _textured(3)
    dis = DISFlow()
    first = dis.flow(a, b)
    dis.flow(c, d)  # an unrelated pair in between must not warm-start the next call
    again = dis.flow(a, b)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, DISFlow().flow(a, b))


def test_the_kept_demo_input_follows_the_demo_image():
    """DIS keeps the last demo image's input (a servo aligns many frames to one keyframe): a demo changed since,
    even the same array changed in place, is normalised afresh."""
    a = _textured(1)
    live = np.roll(a, 2, axis=1)
    dis = DISFlow()
    dis.flow(a, live)
    a[:] = _textured(5)
    np.testing.assert_array_equal(dis.flow(a, live), DISFlow().flow(a, live))


def test_dis_accepts_grey_images_and_matches_rgb_result():
    a = _textured(4)
    b = np.roll(a, 2, axis=1)
    ga, gb = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), cv2.cvtColor(b, cv2.COLOR_RGB2GRAY)
    np.testing.assert_array_equal(DISFlow().flow(a, b), DISFlow().flow(ga, gb))


def test_size_mismatch_names_both_sizes():
    with pytest.raises(CompservoError, match=r"256x192.*128x96"):
        DISFlow().flow(np.zeros((192, 256, 3), np.uint8), np.zeros((96, 128, 3), np.uint8))


def test_dis_rejects_float_images_and_unknown_presets():
    img = np.zeros((32, 32, 3), np.float32)
    with pytest.raises(CompservoError, match="uint8"):
        DISFlow().flow(img, img)
    with pytest.raises(CompservoError, match="ultrafast"):
        DISFlow("slowest")


# ------------------------------------------------------------------------------------------------ oracle


def test_oracle_flow_of_a_sideways_move_over_a_plane():
    h, w, z, d = 48, 64, 0.3, 0.004
    K = _K(300.0, w, h)
    depth = np.full((h, w), z, np.float32)
    depth[5, 7] = 0.0
    T_live = np.eye(4)
    T_live[0, 3] = d  # camera moves +x, so the scene moves -x in the image
    f = oracle_flow(depth, K, np.eye(4), K, T_live)
    assert np.all(np.isnan(f[5, 7]))
    ok = np.isfinite(f[..., 0])
    assert ok.sum() == h * w - 1
    np.testing.assert_allclose(f[ok][:, 0], -300.0 * d / z, rtol=1e-5)
    np.testing.assert_allclose(f[ok][:, 1], 0.0, atol=1e-5)


def test_oracle_flow_is_zero_for_identical_views_and_nan_behind_the_camera():
    K = _K(200.0, 32, 32)
    depth = np.full((32, 32), 0.5, np.float32)
    np.testing.assert_allclose(oracle_flow(depth, K, np.eye(4), K, np.eye(4)), 0.0, atol=1e-4)
    T_behind = np.eye(4)
    T_behind[2, 3] = 1.0  # live camera 1 m forward: the 0.5 m plane is behind it
    assert np.all(np.isnan(oracle_flow(depth, K, np.eye(4), K, T_behind)))


def test_oracle_backend_reads_its_views_and_checks_image_size():
    K = _K(200.0, 32, 24)
    depth = np.full((24, 32), 0.4, np.float32)
    T = np.eye(4)
    T[1, 3] = 0.002
    ora = OracleFlow.from_views(depth, K, np.eye(4), K, T)
    assert ora.name == "oracle" and isinstance(ora, FlowBackend)
    img = np.zeros((24, 32, 3), np.uint8)
    np.testing.assert_array_equal(ora.flow(img, img), oracle_flow(depth, K, np.eye(4), K, T))
    with pytest.raises(CompservoError, match="32x24"):
        ora.flow(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10, 3), np.uint8))


# ------------------------------------------------------------------------------------------------ factory


def test_make_flow_names_and_errors(tmp_path):
    assert isinstance(make_flow(), DISFlow) and make_flow().preset == DEFAULT_DIS_PRESET
    assert make_flow("dis", preset="fast").preset == "fast"
    K = _K()
    ora = make_flow("oracle", demo_depth=np.ones((4, 4), np.float32), K_demo=K, T_world_cam_demo=np.eye(4),
                    K_live=K, T_world_cam_live=np.eye(4))
    assert isinstance(ora, OracleFlow)
    with pytest.raises(CompservoError, match=r"'dis', 'raft', 'oracle'"):
        make_flow("farneback")
    with pytest.raises(CompservoError, match="T_world_cam_live"):
        make_flow("oracle", demo_depth=np.ones((4, 4)), K_demo=K, T_world_cam_demo=np.eye(4), K_live=K)
    with pytest.raises(CompservoError, match="weights"):
        make_flow("raft")
    with pytest.raises(CompservoError, match="radius"):
        make_flow("dis", radius=3)


# ------------------------------------------------------------------------------------------------ RAFT


def test_raft_missing_weights_file_names_the_path(tmp_path):
    missing = tmp_path / "no_such_raft.pth"
    with pytest.raises(CompservoError, match="no_such_raft.pth"):
        RAFTFlow(missing)
    with pytest.raises(CompservoError, match="no_such_raft.pth"):
        make_flow("raft", weights=str(missing))


@pytest.mark.skipif(HAS_TORCHVISION, reason="checks the message shown when torchvision is absent")
def test_raft_without_torchvision_says_what_to_install(tmp_path):
    weights = tmp_path / "raft_small.pth"
    weights.write_bytes(b"not read: torchvision is checked first")
    with pytest.raises(CompservoError) as info:
        RAFTFlow(weights)
    msg = str(info.value)
    assert "torchvision" in msg and "pip install torchvision" in msg and "\n" not in msg


def test_raft_real_run_on_random_weights(tmp_path):
    torch = pytest.importorskip("torch")
    tv = pytest.importorskip("torchvision")
    from torchvision.models.optical_flow import raft_small

    torch.manual_seed(0)
    path = tmp_path / "raft_small_random.pth"
    torch.save(raft_small(weights=None).state_dict(), path)
    raft = RAFTFlow(path, num_flow_updates=2)
    assert raft.variant == "small" and tv is not None
    a = _textured(5, 96)[:60, :76]  # not multiples of 8: exercises the padding and the crop
    f = raft.flow(a, np.roll(a, 1, axis=1))
    assert f.shape == (60, 76, 2) and f.dtype == np.float32 and np.all(np.isfinite(f))


def _fake_torchvision(monkeypatch, seen: dict) -> None:
    """Stand-in torchvision RAFT modules that record their inputs and return a flow that exposes the crop."""
    import sys
    import types

    torch = pytest.importorskip("torch")

    class FakeRAFT(torch.nn.Module):
        def __init__(self, n: int):
            super().__init__()
            self.p = torch.nn.Parameter(torch.zeros(n))

        def forward(self, img1, img2, num_flow_updates: int = 12):
            seen.update(shape=tuple(img1.shape), lo=float(img1.min()), hi=float(img1.max()), updates=num_flow_updates,
                        same_shape=img1.shape == img2.shape)
            _, _, h, w = img1.shape
            x = torch.arange(w, dtype=torch.float32).expand(1, 1, h, w)
            # Channel 0: the column index (checks the crop); channel 1: img1's red (checks which image is first).
            return [torch.zeros(1, 2, h, w), torch.cat([x, img1[:, :1]], dim=1)]

    optical_flow = types.ModuleType("torchvision.models.optical_flow")
    optical_flow.raft_large = lambda weights=None, progress=False: FakeRAFT(2)
    optical_flow.raft_small = lambda weights=None, progress=False: FakeRAFT(3)
    models = types.ModuleType("torchvision.models")
    models.optical_flow = optical_flow
    tv = types.ModuleType("torchvision")
    tv.models = models
    monkeypatch.setitem(sys.modules, "torchvision", tv)
    monkeypatch.setitem(sys.modules, "torchvision.models", models)
    monkeypatch.setitem(sys.modules, "torchvision.models.optical_flow", optical_flow)


@pytest.mark.skipif(HAS_TORCHVISION, reason="the real torchvision is tested above")
def test_raft_code_path_with_a_stand_in_model(monkeypatch, tmp_path):
    """Normalisation, padding to multiples of 8, the crop, demo-first order and the weights_only load."""
    import torch

    seen: dict = {}
    _fake_torchvision(monkeypatch, seen)
    path = tmp_path / "small.pth"
    torch.save({"p": torch.zeros(3)}, path)
    raft = RAFTFlow(path, num_flow_updates=4)
    assert raft.variant == "small"  # the 3-element state_dict does not fit the stand-in raft_large
    demo = _textured(6, 96)[:60, :76]
    live = np.roll(demo, 3, axis=0)
    f = raft.flow(demo, live)
    assert seen["shape"] == (1, 3, 64, 80) and seen["same_shape"] and seen["updates"] == 4
    assert -1.0 <= seen["lo"] < -0.5 and 0.5 < seen["hi"] <= 1.0
    assert f.shape == (60, 76, 2) and f.dtype == np.float32
    np.testing.assert_array_equal(f[..., 0], np.broadcast_to(np.arange(76, dtype=np.float32), (60, 76)))
    np.testing.assert_allclose(f[..., 1], demo[..., 0] / 127.5 - 1.0, atol=1e-6)  # demo went in first
    with pytest.raises(CompservoError, match="raft_large/raft_small"):
        bad = tmp_path / "bad.pth"
        torch.save({"q": torch.zeros(5)}, bad)
        RAFTFlow(bad)
    with pytest.raises(CompservoError, match="plain state_dict"):
        junk = tmp_path / "junk.pth"
        junk.write_bytes(b"\x00not a torch file")
        RAFTFlow(junk)


def test_contrast_normalised_dis_follows_a_motion_under_a_shadow():
    """A low-contrast texture (like wood grain) moved by (3, -2) px, half of it under a soft shadow in the live view
    (the arm's own shadow under another light): raw DIS breaks along the shadow, normalised DIS does not."""
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (160, 160)).astype(np.float32), (0, 0), 1.5)
    tex = (tex - tex.min()) / np.ptp(tex) * 60 + 100
    demo, live = tex[20:148, 20:148], tex[22:150, 17:145]      # content moved by (+3, -2) px
    yy, xx = np.mgrid[0:128, 0:128]
    shadowed = live * (0.55 + 0.45 / (1 + np.exp(-(xx + 0.5 * yy - 80) / 4)))
    to_rgb = lambda g: np.repeat(np.clip(g, 0, 255).astype(np.uint8)[..., None], 3, axis=2)  # noqa: E731
    wrong = {}
    for sigma in (0.0, 6.0):
        f = DISFlow(contrast_sigma=sigma).flow(to_rgb(demo), to_rgb(shadowed))[20:108, 20:108]
        wrong[sigma] = float(np.mean(np.hypot(f[..., 0] - 3.0, f[..., 1] + 2.0) > 1.0))
    assert wrong[0.0] > 0.05 and wrong[6.0] < 0.01, wrong
    with pytest.raises(CompservoError, match="contrast_sigma"):
        DISFlow(contrast_sigma=-1.0)
