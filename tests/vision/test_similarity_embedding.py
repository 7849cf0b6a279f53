"""The VINN-style embedding similarity and its self-supervised encoder training."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from robots.errors import CompservoError
from skills.memory import Bank
from skills.vision.similarity.encoder import EncoderConfig, load_encoder
from skills.vision.similarity.training import TrainConfig, augment, train_encoder
from robots.camera import CameraFrame
from skills.vision.similarity.embedding import EmbeddingSimilarity
from skills.vision.similarity.base import Similarity
from skills.vision.similarity import make_similarity

# A few steps on a tiny bank: enough to exercise every path, far too little for a useful encoder.
QUICK = dict(steps=4, batch_size=16)


@pytest.fixture(scope="module")
def tiny_bank(tmp_path_factory) -> Path:
    from executive.evaluation.recording import record_bank
    from robots.sim.tasks import make_env

    folder = tmp_path_factory.mktemp("vinn") / "bank"
    env = make_env("shape_sort", "iiwa")
    try:
        record_bank(env, Bank(folder), demos=3, seed=0)
    finally:
        env.close()
    return folder


@pytest.fixture(scope="module")
def trained(tiny_bank) -> Path:
    return train_encoder(tiny_bank, seed=0, progress=False, **QUICK)


def _keyframe(bank: Path, demo: str, name: str):
    return next(k for k in Bank.open(bank).load(demo).keyframes if k.name == name)


def _frame(kf) -> CameraFrame:
    return CameraFrame(kf.rgb, kf.depth, None)


# ------------------------------------------------------------------------------------------- fast, no sim

def test_missing_encoder_names_path_and_the_command(tmp_path):
    with pytest.raises(CompservoError, match=r"no trained encoder at .*encoder\.pt.*compservo train-encoder"):
        EmbeddingSimilarity(tmp_path)
    with pytest.raises(CompservoError, match="compservo train-encoder"):
        make_similarity("vinn", encoder=tmp_path / "encoder.pt")
    with pytest.raises(CompservoError, match="compservo train-encoder"):
        load_encoder(tmp_path)


def test_unknown_pooling_is_a_user_error(tmp_path):
    with pytest.raises(CompservoError, match="pooling"):
        EmbeddingSimilarity(tmp_path, pooling="max")


def test_bad_configs_are_rejected():
    with pytest.raises(CompservoError):
        EncoderConfig(channels=(32, 64), strides=(2,))
    with pytest.raises(CompservoError):
        EncoderConfig(input_size=100)             # not divisible by the total stride
    with pytest.raises(CompservoError):
        TrainConfig(crop_side=(0.9, 0.5))


def test_augment_is_seeded_and_stays_in_range():
    x = torch.rand(4, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    cfg = TrainConfig()
    a = augment(x, cfg, torch.Generator().manual_seed(7))
    b = augment(x, cfg, torch.Generator().manual_seed(7))
    c = augment(x, cfg, torch.Generator().manual_seed(8))
    assert a.shape == x.shape
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    assert float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    assert not torch.allclose(a, x, atol=1e-3)   # it does change the image


def test_vision_modules_import_no_simulator():
    code = ("import sys, skills.vision.similarity.embedding, skills.vision.similarity.training; "
            "print(any(m.split('.')[0] in ('pybullet', 'robots.sim') or m.startswith('robots.sim') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------------------------------------- with a tiny bank

@pytest.mark.slow
def test_training_writes_weights_and_sidecar(tiny_bank, trained):
    assert trained == tiny_bank / "encoder.pt"
    meta = json.loads((tiny_bank / "encoder.json").read_text())
    assert meta["bank_demo_ids"] == Bank.open(tiny_bank).ids
    assert meta["seed"] == 0 and meta["training"]["steps"] == QUICK["steps"]
    assert np.isfinite(meta["final_loss"]) and meta["final_loss"] > 0
    assert meta["images"] == sum(len(Bank.open(tiny_bank).load(i).keyframes) for i in meta["bank_demo_ids"])
    assert not list(tiny_bank.glob(".tmp-*"))    # atomic writes leave no temp files behind
    model, loaded = load_encoder(tiny_bank)
    assert not model.training
    assert 100_000 <= loaded["parameters"] <= 300_000
    c, h, w = loaded["feature_map"]
    with torch.no_grad():
        out = model(torch.zeros(1, 3, model.config.input_size, model.config.input_size))
    assert tuple(out.shape) == (1, c, h, w) and h > 1 and w > 1   # a spatial map, for masked pooling


@pytest.mark.slow
def test_training_is_deterministic_per_seed(tiny_bank, trained, tmp_path):
    copy = tmp_path / "bank"
    shutil.copytree(tiny_bank, copy)
    for f in ("encoder.pt", "encoder.json"):
        (copy / f).unlink()
    train_encoder(copy, seed=0, progress=False, **QUICK)
    first = json.loads((tiny_bank / "encoder.json").read_text())
    again = json.loads((copy / "encoder.json").read_text())
    assert again["sha256"] == first["sha256"]
    assert again["final_loss"] == first["final_loss"]
    train_encoder(copy, seed=1, progress=False, **QUICK)
    assert json.loads((copy / "encoder.json").read_text())["sha256"] != first["sha256"]
    # A retrained encoder must invalidate cached edge weights.
    assert EmbeddingSimilarity(copy).key() != EmbeddingSimilarity(tiny_bank).key()


@pytest.mark.slow
def test_scores_are_in_range_deterministic_and_self_is_best(tiny_bank, trained):
    sim = make_similarity("vinn", encoder=trained)
    assert isinstance(sim, Similarity) and sim.name == "vinn"
    assert "vinn(" in sim.key() and json.loads((tiny_bank / "encoder.json").read_text())["sha256"][:16] in sim.key()
    shape = _keyframe(tiny_bank, "demo_0000", "pre_grasp")       # close-up of the shape on the table
    sorter = _keyframe(tiny_bank, "demo_0000", "insert")         # the shape held over the sorter lid
    other_shape = _keyframe(tiny_bank, "demo_0001", "pre_grasp")
    cands = [_frame(shape), _frame(sorter), _frame(other_shape)]
    masks = [shape.mask, sorter.mask, other_shape.mask]
    s = sim.score(_frame(shape), cands, masks)
    assert s.shape == (3,) and s.dtype == np.float64
    assert np.all((s >= 0) & (s <= 1))
    assert s[0] == pytest.approx(1.0, abs=1e-5)
    assert s[0] > s[1] and s[0] > s[2]
    np.testing.assert_array_equal(s, sim.score(_frame(shape), cands, masks))
    # Batching must not change a score.
    single = [sim.score(_frame(shape), [c], [m])[0] for c, m in zip(cands, masks)]
    np.testing.assert_allclose(s, single, atol=1e-6)
    for pooling in ("global", "cells"):
        t = EmbeddingSimilarity(trained, pooling=pooling).score(_frame(shape), cands, masks)
        assert np.all((t >= 0) & (t <= 1))
        np.testing.assert_array_equal(t, EmbeddingSimilarity(trained, pooling=pooling).score(_frame(shape), cands,
                                                                                              masks))
    # Cells compare the same cell of both images: the frame itself matches in every one. (Global pooling compares
    # the whole query with the candidate's masked region, which need not favour the frame itself.)
    cells = EmbeddingSimilarity(trained, pooling="cells").score(_frame(shape), cands, masks)
    assert cells[0] == pytest.approx(1.0, abs=1e-5) and cells[0] > cells[1]


@pytest.mark.slow
def test_score_checks_its_inputs(trained, tiny_bank):
    sim = EmbeddingSimilarity(trained)
    kf = _keyframe(tiny_bank, "demo_0000", "pre_grasp")
    with pytest.raises(CompservoError, match="mask"):
        sim.score(_frame(kf), [_frame(kf)], [np.zeros_like(kf.mask)])
    with pytest.raises(CompservoError, match="masks"):
        sim.score(_frame(kf), [_frame(kf)], [])
    assert sim.score(_frame(kf), [], []).shape == (0,)


@pytest.mark.slow
def test_corrupt_or_mismatched_encoder_files_raise(trained, tmp_path):
    pt, js = tmp_path / "encoder.pt", tmp_path / "encoder.json"
    shutil.copy(trained, pt)
    with pytest.raises(CompservoError, match="encoder.json"):
        load_encoder(pt)                                         # weights without their sidecar
    shutil.copy(trained.with_suffix(".json"), js)
    pt.write_bytes(pt.read_bytes()[:1000])                       # truncated copy: hash no longer matches
    with pytest.raises(CompservoError, match=r"does not match.*compservo train-encoder"):
        EmbeddingSimilarity(pt)
    meta = json.loads(js.read_text())
    del meta["sha256"]
    js.write_text(json.dumps(meta))
    with pytest.raises(CompservoError, match=r"corrupt.*compservo train-encoder"):
        load_encoder(pt)
    js.write_text("{not json")
    with pytest.raises(CompservoError, match="unreadable"):
        load_encoder(pt)


def test_an_encoder_trained_by_other_code_is_not_current(trained, tiny_bank, monkeypatch):
    from skills.vision.similarity import encoder
    assert encoder.encoder_is_current(tiny_bank)
    meta = json.loads(trained.with_suffix(".json").read_text())
    assert meta["code"] == encoder.encoder_code_digest()
    monkeypatch.setattr(encoder, "encoder_code_digest", lambda: "changed-code")
    assert not encoder.encoder_is_current(tiny_bank)
    assert not encoder.encoder_is_current(tiny_bank.parent / "nowhere")
