"""The realism layer: the D435 depth model, the profiles, and the one place (Realism) that applies them."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.errors import CompservoError
from robots.sim.camera import WristCamera
from robots.sim.profiles import PROFILES, CalibrationProfile, LightingProfile, load_profile, profile_path
from robots.sim.realism import Realism
from robots.sim.tasks import make_env
from robots.sim.stereo_depth import occlusion_shadow

FX_RENDER = 326.6


def _flat(z: float, size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    return np.full((size, size), z, np.float32), np.full((size, size), 120.0, np.float32)


@pytest.mark.parametrize("z", [0.4, 0.8, 1.6])
def test_depth_error_grows_with_the_square_of_the_distance_as_the_model_says(z):
    model = load_profile("realistic").depth
    depth, grey = _flat(z)
    errors = [model.apply(depth, grey, FX_RENDER, np.random.default_rng(s)) - z for s in range(4)]
    measured = float(np.std(np.concatenate([e.ravel() for e in errors])))
    # The model's noise plus the rounding to whole depth units (uniform: unit^2 / 12).
    expected = float(np.sqrt(model.sigma_z(z) ** 2 + model.depth_unit ** 2 / 12))
    assert abs(measured - expected) < 0.15 * expected, (measured, expected)


def test_depth_noise_is_correlated_between_neighbours_and_quantised():
    model = load_profile("realistic").depth
    depth, grey = _flat(1.0)
    out = model.apply(depth, grey, FX_RENDER, np.random.default_rng(0)).astype(np.float64) - 1.0
    corr = np.corrcoef(out[:, :-1].ravel(), out[:, 1:].ravel())[0, 1]
    assert corr > 0.3                                 # white per-pixel noise would give ~0
    steps = np.unique(np.round((out + 1.0) / model.depth_unit, 6))
    assert np.allclose(steps, np.round(steps))       # whole depth units only


def test_holes_below_min_z_and_at_depth_discontinuities():
    model = load_profile("realistic").depth
    depth, grey = _flat(0.30)
    depth[100:150, 100:150] = 0.15                    # a box top closer than the D435's minimum range
    depth[20:60, 180:230] = 0.25                      # a step that is in range
    out = model.apply(depth, grey, FX_RENDER, np.random.default_rng(0))
    assert np.all(out[100:150, 100:150] == 0)
    assert np.all(out[30:50, 200:215] > 0)            # inside the in-range step: valid
    assert np.all(out[30:50, 180] == 0) or np.all(out[30:50, 179] == 0)   # its edge: invalid
    assert np.mean(out[200:250, 20:80] > 0) > 0.99     # the flat floor keeps its depth


def test_occlusion_shadow_lies_beside_near_objects_and_has_the_stereo_width():
    z = np.full((8, 200), 0.30)
    z[:, 100:140] = 0.25
    shadow = occlusion_shadow(z, FX_RENDER * 0.05)
    width = FX_RENDER * 0.05 * (1 / 0.25 - 1 / 0.30)  # disparity difference in pixels
    cols = np.flatnonzero(shadow[0])
    assert cols.size and cols.max() < 100            # left of the near object, on the far surface
    assert abs(cols.size - width) <= 1.5


def test_a_bad_profile_is_one_error_naming_the_file_and_the_key(tmp_path):
    with pytest.raises(CompservoError, match="unknown realism profile 'nope'"):
        load_profile("nope")
    with pytest.raises(CompservoError, match="not found"):
        load_profile(tmp_path / "missing.yaml")
    text = profile_path("realistic").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("read_noise_e:", "read_nois_e:"))
    with pytest.raises(CompservoError, match=r"bad.yaml.*'colour.read_nois_e'"):
        load_profile(bad)
    bad.write_text(text.replace("subpixel_rms: 0.08", "subpixel_rms: -0.08"))
    with pytest.raises(CompservoError, match=r"bad.yaml.*'depth.subpixel_rms' must not be negative"):
        load_profile(bad)
    bad.write_text(text.replace("exposure: [0.85, 1.15]", "exposure: [1.15, 0.85]"))
    with pytest.raises(CompservoError, match=r"'colour.exposure' is a range"):
        load_profile(bad)


def test_the_cli_reports_a_bad_profile_in_one_line_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("lighting:\n  ambient: [0.5, 0.6]\n  glare: 3\n")
    r = subprocess.run([sys.executable, "-m", "executive.cli", "realism", "show", str(bad)], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "lighting.glare" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("name", PROFILES)
def test_shipped_profiles_load_and_every_realistic_number_names_its_source(name):
    prof = load_profile(name)
    assert prof.name == name
    if name in ("realistic", "plain"):
        for section, body in prof.values().items():
            for key in body or {}:
                src = prof.sources.get(f"{section}.{key}", "") or prof.sources.get(section, "")
                assert src, f"{name}.yaml: {section}.{key} has no source comment"


def _render(env):
    f = env.robot.render().frame
    return f.rgb.copy(), f.depth.copy()


@pytest.mark.slow
def test_ideal_reproduces_the_exact_world():
    env = make_env("shape_sort", "iiwa", realism="ideal")
    try:
        env.reset(seed=3)
        rgb, depth = _render(env)
        # The world before the profiles: the nominal camera pose, TinyRenderer's one fixed light, no sensor model.
        cam = WristCamera(env.spec_robot.camera, env.world.client)
        import pybullet as p
        from robots.sim.camera import T_CV_GL
        view = np.linalg.inv(env.robot.tcp_pose() @ env.spec_robot.camera.T_tcp_cam @ T_CV_GL)
        _, _, rgba, _, _ = p.getCameraImage(256, 256, viewMatrix=view.T.reshape(-1).tolist(),
                                            projectionMatrix=cam.projection, renderer=p.ER_TINY_RENDERER,
                                            lightDirection=[0.4, -0.3, 1.0], shadow=1, lightAmbientCoeff=0.55,
                                            lightDiffuseCoeff=0.45, lightSpecularCoeff=0.05,
                                            physicsClientId=env.world.client)
        assert np.array_equal(rgb, np.asarray(rgba, np.uint8).reshape(256, 256, 4)[..., :3])
        assert np.all(depth > 0)
        obs = env.robot.observe()
        assert np.array_equal(obs.T_tcp_cam, env.spec_robot.camera.T_tcp_cam)
    finally:
        env.close()


@pytest.mark.slow
def test_same_seed_same_noisy_frames_and_two_seeds_light_the_scene_differently():
    env = make_env("shape_sort", "ur3", realism="realistic")
    try:
        env.reset(seed=11)
        a = _render(env)
        light_a = env.realism.light
        env.reset(seed=11)
        b = _render(env)
        env.reset(seed=12)
        light_c = env.realism.light
    finally:
        env.close()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert light_a != light_c
    # Only the light differs: the same scene under the light of two seeds renders differently.
    prof = dataclasses.replace(load_profile("ideal"), lighting=load_profile("realistic").lighting)
    frames = []
    for seed in (11, 12):
        env = make_env("shape_sort", "ur3", realism=prof)
        try:
            env.reset(seed=11)
            env.realism.light = Realism(prof, "ur3", seed, np.eye(4), np.eye(3)).light
            frames.append(_render(env)[0].astype(float))
        finally:
            env.close()
    assert np.abs(frames[0] - frames[1]).mean() > 3.0


@pytest.mark.slow
def test_a_camera_offset_renders_exactly_like_a_moved_camera():
    calib = CalibrationProfile(mount_translation_mm=3.0, mount_rotation_deg=1.0)
    prof = dataclasses.replace(load_profile("ideal"), calibration=calib)
    env = make_env("shape_sort", "iiwa", realism=prof)
    try:
        env.reset(seed=5)
        rgb, depth = _render(env)
        r = env.realism
        offset = np.linalg.inv(r.T_tcp_cam_nominal) @ r.T_tcp_cam
        assert np.linalg.norm(offset[:3, 3]) > 1e-3
        # An exact camera moved to where the true mount puts it sees the same image.
        moved = env.robot.camera.render(env.robot.tcp_pose() @ env.spec_robot.camera.T_tcp_cam @ offset).frame
        assert np.array_equal(rgb, moved.rgb) and np.array_equal(depth, moved.depth)
        # And the method is told the nominal mount.
        assert np.array_equal(env.robot.observe().T_tcp_cam, env.spec_robot.camera.T_tcp_cam)
    finally:
        env.close()


def test_realism_draws_are_per_robot_for_the_mount_and_per_episode_for_the_light():
    prof = load_profile("realistic")
    a = Realism(prof, "ur3", 1, np.eye(4), np.eye(3))
    b = Realism(prof, "ur3", 2, np.eye(4), np.eye(3))
    c = Realism(prof, "iiwa", 1, np.eye(4), np.eye(3))
    assert np.array_equal(a.T_tcp_cam, b.T_tcp_cam)      # one robot's camera, every episode
    assert not np.array_equal(a.T_tcp_cam, c.T_tcp_cam)
    assert a.light != b.light
    harsh = load_profile("harsh")
    assert not np.array_equal(Realism(harsh, "ur3", 1, np.eye(4), np.eye(3)).T_tcp_cam,
                              Realism(harsh, "ur3", 2, np.eye(4), np.eye(3)).T_tcp_cam)   # re-mounted
    assert LightingProfile() == load_profile("ideal").lighting


def test_scaling_one_factor_leaves_the_others_alone():
    base = load_profile("realistic")
    noisy = base.scaled(depth_noise=3.0)
    assert noisy.depth.subpixel_rms == pytest.approx(3 * base.depth.subpixel_rms)
    assert noisy.depth.min_z == base.depth.min_z and noisy.lighting == base.lighting and noisy.key() != base.key()
    assert base.scaled(distractors=4).scene.distractors == (4, 4)
    with pytest.raises(CompservoError, match="unknown realism factor"):
        base.scaled(glare=1.0)


# --- issue 22: the model fixes, each against its source ---------------------------------------------------------
K_SIM = np.array([[FX_RENDER, 0.0, 127.5], [0.0, FX_RENDER, 127.5], [0.0, 0.0, 1.0]])


def test_demos_share_the_session_mount_and_episodes_add_their_own_remount():
    harsh = load_profile("harsh")
    demos = [Realism(harsh, "ur3", s, np.eye(4), K_SIM, demonstration=True) for s in (1, 2)]
    episodes = [Realism(harsh, "ur3", s, np.eye(4), K_SIM) for s in (1, 2)]
    assert np.array_equal(demos[0].T_tcp_cam, demos[1].T_tcp_cam)            # one session, one mount
    assert np.array_equal(demos[0].T_tcp_cam, episodes[0].T_tcp_cam_session)
    assert not np.array_equal(episodes[0].T_tcp_cam, episodes[1].T_tcp_cam)
    for demo, episode in zip(demos, episodes):
        # The episode's camera is the demo's, re-mounted by the episode's own draw; nothing else differs.
        assert np.allclose(np.linalg.inv(demo.T_tcp_cam) @ episode.T_tcp_cam, episode.remount, atol=1e-12)
        assert np.linalg.norm(episode.remount[:3, 3]) > 1e-4
        assert demo.light == episode.light and demo.gain == episode.gain and np.array_equal(demo.K, episode.K)
        assert demo.truth()["demonstration"] and not episode.truth()["demonstration"]
        demo.end_demonstration()                     # a keyframe recorded as a demo, then servoed to as an episode
        assert np.array_equal(demo.T_tcp_cam, episode.T_tcp_cam) and not demo.truth()["demonstration"]


def test_the_remount_spread_is_the_profile_s():
    harsh = load_profile("harsh")
    c = harsh.calibration
    remounts = [Realism(harsh, "ur3", s, np.eye(4), K_SIM).remount for s in range(600)]
    t_mm = np.array([T[:3, 3] for T in remounts]) * 1e3
    r_deg = np.rad2deg([Rotation.from_matrix(T[:3, :3]).as_rotvec() for T in remounts])
    # 600 draws per axis: the std is known to ~3 %.
    assert np.allclose(t_mm.std(axis=0), c.remount_translation_mm, rtol=0.1)
    assert np.allclose(r_deg.std(axis=0), c.remount_rotation_deg, rtol=0.1)
    assert np.allclose(t_mm.mean(axis=0), 0.0, atol=0.2)
    assert np.all(Realism(load_profile("realistic"), "ur3", 4, np.eye(4), K_SIM).remount == np.eye(4))


@pytest.mark.slow
def test_the_recorder_resets_as_a_demonstration_on_the_session_mount(monkeypatch):
    from executive.evaluation import recording
    monkeypatch.setattr(recording, "run_expert", lambda env, **_: {"success": False, "failed_at": "stub"})
    env = make_env("shape_sort", "ur3", realism="harsh")
    try:
        mounts = []
        for seed in (21, 22):
            assert recording.record_demo(env, seed)[0] is None
            assert env.realism.demonstration and not env.truth.distractor_ids
            mounts.append(env.realism.T_tcp_cam.copy())
        env.reset(seed=22)
        episode = env.realism.T_tcp_cam.copy()
    finally:
        env.close()
    assert np.array_equal(mounts[0], mounts[1])
    assert not np.allclose(mounts[1], episode, atol=1e-6)


def _neutral_patch(light: dict) -> np.ndarray:
    """TinyRenderer's image of a neutral grey floor seen from above under `light` (nothing casts a shadow)."""
    import pybullet as p
    client = p.connect(p.DIRECT)
    try:
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[1, 1, 0.01], rgbaColor=[0.6, 0.6, 0.6, 1],
                                  physicsClientId=client)
        p.createMultiBody(0, -1, vis, basePosition=[0, 0, -0.01], physicsClientId=client)
        view = p.computeViewMatrix([0, 0, 0.4], [0, 0, 0], [0, 1, 0])
        proj = p.computeProjectionMatrixFOV(42.8, 1.0, 0.02, 2.0)
        _, _, rgba, _, _ = p.getCameraImage(64, 64, view, proj, renderer=p.ER_TINY_RENDERER, **light,
                                            physicsClientId=client)
    finally:
        p.disconnect(client)
    return np.asarray(rgba, np.uint8).reshape(64, 64, 4)[..., :3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auto_white_balance_makes_a_neutral_patch_neutral_under_a_warm_light(seed):
    base = load_profile("realistic")
    warm = dataclasses.replace(base, lighting=dataclasses.replace(base.lighting, colour_temperature_k=(3000, 3000)))
    r = Realism(warm, "ur3", seed, np.eye(4), K_SIM)
    raw = _neutral_patch(r.light)
    rgb, _ = r.measure(raw, np.full(raw.shape[:2], 0.4, np.float32))

    def chroma(img):
        linear = ((img[8:-8, 8:-8].reshape(-1, 3).astype(float) / 255.0) ** 2.2).mean(axis=0)
        return linear / linear[1]
    assert chroma(raw)[2] < 0.8                          # unbalanced, a 3000 K light casts far beyond the residual
    residual = r.white_balance / r.white_balance[1]
    assert np.allclose(chroma(rgb) / residual, 1.0, atol=0.02)    # balanced up to the residual drawn
    w = base.colour.white_balance
    assert np.all(np.abs(chroma(rgb) - 1.0) <= (1 + w) / (1 - w) - 1 + 0.02)


@pytest.mark.parametrize("gain", [4.0, 6.0])
def test_colour_noise_is_the_emva_sigma_over_the_root_of_the_native_pixels_averaged(gain):
    r = Realism(load_profile("realistic"), "ur3", 0, np.eye(4), K_SIM)
    model = r.colour_model
    # The frame is the 1920x1080 image's 1080 rows cropped and resized to 256: (1080/256)^2 native pixels each.
    assert model.native_pixels == pytest.approx((1080 / 256) ** 2, rel=0.03)
    grey = 128
    out = model.apply(np.full((256, 256, 3), grey, np.uint8), 1.0, np.ones(3), 0.0, gain, np.random.default_rng(0))
    linear = (grey / 255) ** 2.2
    electrons = linear * model.full_well_e / gain
    sigma_linear = np.sqrt(electrons + model.read_noise_e ** 2) / np.sqrt(model.native_pixels) * gain / model.full_well_e
    sigma_grey = 255 / 2.2 * linear ** (1 / 2.2 - 1) * sigma_linear   # through the display gamma
    expected = np.sqrt(sigma_grey ** 2 + 1 / 12)                        # and the rounding to 8 bits
    measured = out.astype(float).std()
    assert measured == pytest.approx(expected, rel=0.04)
    assert measured < 0.5 * np.sqrt((sigma_grey * np.sqrt(model.native_pixels)) ** 2 + 1 / 12)   # not per pixel


def test_the_depth_scale_bias_shows_in_measured_depth_at_the_drawn_scale():
    prof = load_profile("realistic")
    scales = []
    for robot in ("ur3", "iiwa"):
        r = Realism(prof, robot, 0, np.eye(4), K_SIM)
        depth, grey = _flat(0.4)
        _, measured = r.measure(np.repeat(grey[..., None], 3, axis=2).astype(np.uint8), depth)
        ratio = float(np.mean(measured[measured > 0] / 0.4))
        assert ratio == pytest.approx(r.depth_scale, abs=5e-4)
        assert r.truth()["depth_scale"] == pytest.approx(r.depth_scale)
        scales.append(r.depth_scale)
    assert max(abs(s - 1) for s in scales) > 0.005      # the bias is there at the source's scale
    # One bias per camera, drawn like the mount: its spread over many cameras is the profile's.
    many = [Realism(prof, f"robot{i}", 0, np.eye(4), K_SIM).depth_scale for i in range(500)]
    assert np.std(many) == pytest.approx(prof.depth.scale_error, rel=0.1)
    assert Realism(prof, "ur3", 0, np.eye(4), K_SIM).depth_scale == Realism(prof, "ur3", 9, np.eye(4), K_SIM).depth_scale


def test_plain_is_realistic_with_a_plain_table_plain_shapes_and_no_distractors():
    plain, realistic = load_profile("plain"), load_profile("realistic")
    a, b = plain.values(), realistic.values()
    differ = {(s, k) for s in b for k in (b[s] or {}) if a[s][k] != b[s][k]}
    assert differ == {("scene", "table"), ("scene", "objects"), ("scene", "distractors")}
    assert (plain.scene.table, plain.scene.objects, plain.scene.distractors) == ("plain", "plain", (0, 0))
    r = subprocess.run([sys.executable, "-m", "executive.cli", "realism", "show", "plain", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    shown = json.loads(r.stdout)
    assert shown["name"] == "plain" and shown["sections"]["scene"]["table"]["value"] == "plain"
    assert "Calvert" in shown["sections"]["depth"]["scale_error"]["source"]
