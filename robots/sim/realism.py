"""The `Realism` that applies a realism profile (robots/sim/profiles.py) to one episode.

A profile (`robots/data/realism/NAME.yaml`, or a user's file) says how the wrist camera measures depth and colour,
how the scene is lit, how far the camera's true mount and intrinsics are from the nominal calibration, how the
arm lands, and what the scene looks like. `Realism(profile, robot, seed)` draws one episode's values from it and is
the one place that applies them: the sim arm renders through it and moves through it, the scene builds its table,
objects and distractors from it. The skills never see it: observations carry the nominal calibration (or one a hand-eye
calibration measured, `SimRobot.use_camera_calibration`), and its draws go into the episode's JSON as evaluation
truth only.
"""
from __future__ import annotations

import dataclasses
import zlib

import numpy as np
from scipy.spatial.transform import Rotation

from robots.sim.colour_noise import ColourModel, auto_white_balance
from robots.sim.profiles import (NOMINAL_LIGHT, NOMINAL_LIGHT_DIRECTION, TABLE_TEXTURES, ColourProfile, LightingProfile,
                                 Range, RealismProfile, blackbody_rgb, load_profile)


def _stable_seed(text: str) -> int:
    return zlib.crc32(text.encode())


def _pose(translation_m: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = translation_m
    return T


def _uniform(rng: np.random.Generator, r: Range) -> float:
    return float(r[0]) if r[0] == r[1] else float(rng.uniform(*r))


# ISO 9283 pose repeatability RP = mean + 3 std of the distances to the barycentre. For an isotropic Gaussian error
# of std s per axis the distance has mean 1.596 s and std 0.673 s (Maxwell), so RP = 3.62 s.
ISO_RP_PER_SIGMA = 1.596 + 3 * 0.673


class Realism:
    """One episode's imperfections. The same profile, robot and seed give the same draws and the same frames.

    Per robot (the same in recording and in every episode, as one robot's camera is): the camera's true mount in
    the session the demos were recorded in, its intrinsics and its depth-scale bias. Per episode (`seed`): light,
    exposure, gain, white balance residual, defocus, a re-mount since the demos were recorded (harsh), table,
    friction and mass, how many distractors. Per frame: colour and depth noise (a stream that advances per render).

    `demonstration`: the scene is a demonstration's recording, so the camera is on the session's mount (no re-mount);
    every other draw is the same as the episode's of that seed.
    """

    STREAM = 0x5EA1   # keeps the realism draws apart from the scene's own generator, whatever the seed

    def __init__(self, profile: RealismProfile | str, robot: str, seed: int | None, T_tcp_cam: np.ndarray,
                 K: np.ndarray, demonstration: bool = False):
        self.profile = p = load_profile(profile)
        self.robot = robot
        self.T_tcp_cam_nominal, self.K_nominal = np.asarray(T_tcp_cam, float), np.asarray(K, float)
        seed = 0 if seed is None else int(seed)
        robot_rng = np.random.default_rng([_stable_seed(robot), self.STREAM])
        rng = np.random.default_rng([seed, self.STREAM])
        self.frame_rng = np.random.default_rng([seed, self.STREAM, 1])
        self.motion_rng = np.random.default_rng([seed, self.STREAM, 2])
        self.scene_rng = np.random.default_rng([seed, self.STREAM, 3])
        c = p.calibration
        mount = _pose(robot_rng.normal(0, 1, 3) * c.mount_translation_mm * 1e-3,
                      robot_rng.normal(0, 1, 3) * np.deg2rad(c.mount_rotation_deg))
        focal = 1.0 + robot_rng.normal(0, 1, 2) * c.focal_error
        principal = robot_rng.normal(0, 1, 2) * c.principal_point_px
        # Drawn last from the robot's stream, so that the mount and intrinsics above stay what they were.
        self.depth_scale = 1.0 + float(robot_rng.normal()) * (p.depth.scale_error if p.depth is not None else 0.0)
        # The re-mount is drawn for a demonstration too (and not applied), so that its other draws are the episode's.
        self.remount = _pose(rng.normal(0, 1, 3) * c.remount_translation_mm * 1e-3,
                             rng.normal(0, 1, 3) * np.deg2rad(c.remount_rotation_deg))
        self.demonstration = bool(demonstration)
        self.T_tcp_cam_session = self.T_tcp_cam_nominal @ mount
        self.T_tcp_cam = self.T_tcp_cam_session if self.demonstration else self.T_tcp_cam_session @ self.remount
        self.K = self.K_nominal.copy()
        self.K[0, 0] *= focal[0]
        self.K[1, 1] *= focal[1]
        self.K[:2, 2] += principal
        self.light = self._draw_light(rng)
        col = p.colour
        self.exposure = _uniform(rng, col.exposure)
        self.gain = _uniform(rng, col.gain)
        self.white_balance = 1.0 + rng.uniform(-1, 1, 3) * col.white_balance
        self.blur_sigma = _uniform(rng, col.blur_sigma_px)
        # The frame is the native image cropped and resized: (native f / frame f)^2 native pixels per frame pixel.
        native = (col.native_focal_px / self.K[0, 0]) ** 2 if col.native_focal_px > 0 else 1.0
        self.colour_model = ColourModel(col.full_well_e, col.read_noise_e, max(1.0, float(native)))
        self.repeatability_sigma = p.actuation.repeatability_mm.get(robot, 0.0) * 1e-3 / ISO_RP_PER_SIGMA
        s = p.scene
        self.table_texture = (str(rng.choice(TABLE_TEXTURES)) if s.table == "varied" else s.table)
        self.table_colour = np.clip(np.array([150.0, 120.0, 90.0]) + rng.uniform(-1, 1, 3) * s.table_colour_jitter,
                                    0, 255).round()
        self.distractor_count = int(rng.integers(s.distractors[0], s.distractors[1] + 1))
        self.friction_draws = rng.uniform(0, 1, 8)        # per object, in a fixed order (see object_dynamics)
        self.mass_draws = rng.uniform(0, 1, 8)
        self.distractors: list[dict] = []                  # filled by the scene that places them
        # The colour stream's latency, from a stream of its own so that the draws above stay what they were.
        self.image_latency = _uniform(np.random.default_rng([seed, self.STREAM, 5]), col.latency_s)

    def end_demonstration(self) -> None:
        """From here on an episode: the camera re-mounted by this seed's draw (evaluation, e.g. a keyframe recorded as
        a demo, then servoed to as an episode). Nothing changes for a scene reset as an episode."""
        if self.demonstration:
            self.T_tcp_cam = self.T_tcp_cam @ self.remount
            self.demonstration = False

    def redraw_light(self, seed: int) -> None:
        """Another light from the profile (another day in the lab); evaluation only, e.g. between keyframe and servo."""
        self.light = self._draw_light(np.random.default_rng([int(seed), self.STREAM, 4]))

    def _draw_light(self, rng: np.random.Generator) -> dict:
        lt = self.profile.lighting
        if lt == LightingProfile():
            return dict(NOMINAL_LIGHT)
        d = np.asarray(NOMINAL_LIGHT_DIRECTION) / np.linalg.norm(NOMINAL_LIGHT_DIRECTION)
        # A direction uniform over the spherical cap of half-angle `direction_cone_deg` around the nominal one.
        cos_max = np.cos(np.deg2rad(lt.direction_cone_deg))
        cos_t = rng.uniform(cos_max, 1.0)
        phi = rng.uniform(0, 2 * np.pi)
        a = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(d, a)
        sin_t = np.sqrt(1 - cos_t ** 2)
        direction = cos_t * d + sin_t * (np.cos(phi) * a + np.sin(phi) * b)
        light = dict(lightDirection=direction.tolist(), shadow=int(lt.shadows),
                     lightAmbientCoeff=_uniform(rng, lt.ambient), lightDiffuseCoeff=_uniform(rng, lt.diffuse),
                     lightSpecularCoeff=_uniform(rng, lt.specular))
        if lt.colour_temperature_k[1] > 0:
            light["lightColor"] = blackbody_rgb(_uniform(rng, lt.colour_temperature_k)).tolist()
        return light

    # --- the camera ---------------------------------------------------------------------------------------------
    @property
    def camera_exact(self) -> bool:
        return np.array_equal(self.T_tcp_cam, self.T_tcp_cam_nominal) and np.array_equal(self.K, self.K_nominal)

    def white_balance_gains(self) -> np.ndarray:
        """(3,) the camera's per-channel gains: auto white balance for this light, times the residual drawn."""
        light = self.light
        if "lightColor" not in light:
            return self.white_balance
        awb = auto_white_balance(light["lightColor"], light["lightDirection"], light["lightAmbientCoeff"],
                                 light["lightDiffuseCoeff"], light["lightSpecularCoeff"])
        return awb * self.white_balance

    def measure(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the camera reports for the exact rendered rgb and depth (this frame's noise drawn here)."""
        p = self.profile
        out_rgb = rgb
        # A camera with latency alone (no noise model) delivers the renderer's colours.
        if dataclasses.replace(p.colour, latency_s=(0.0, 0.0)) != ColourProfile() or "lightColor" in self.light:
            out_rgb = self.colour_model.apply(rgb, self.exposure, self.white_balance_gains(), self.blur_sigma,
                                              self.gain, self.frame_rng)
        out_depth = depth
        if p.depth is not None:
            grey = rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
            out_depth = p.depth.apply(depth, grey, self.K[0, 0], self.frame_rng, self.depth_scale)
        return out_rgb, out_depth

    # --- the arm --------------------------------------------------------------------------------------------------
    def landing_error(self) -> np.ndarray:
        """A TCP offset for one commanded motion (the arm's repeatability); identity in a perfect arm."""
        if self.repeatability_sigma <= 0:
            return np.eye(4)
        T = np.eye(4)
        T[:3, 3] = self.motion_rng.normal(0, self.repeatability_sigma, 3)
        return T

    def latency_ticks(self, dt: float) -> int:
        return int(round(self.profile.actuation.latency_s / dt))

    # --- the scene ------------------------------------------------------------------------------------------------
    def object_dynamics(self, index: int) -> tuple[float, float]:
        """(lateral friction, mass kg) of the scene's `index`-th shape."""
        s = self.profile.scene
        i = index % len(self.friction_draws)
        f = s.friction[0] + (s.friction[1] - s.friction[0]) * self.friction_draws[i]
        m = s.mass_kg[0] + (s.mass_kg[1] - s.mass_kg[0]) * self.mass_draws[i]
        return float(f), float(m)

    def truth(self) -> dict:
        """The draws, JSON-ready: evaluation truth for the episode's result (the method never reads them)."""
        d = np.linalg.inv(self.T_tcp_cam_nominal) @ self.T_tcp_cam
        return {
            "profile": self.profile.name, "profile_key": self.profile.key(), "demonstration": self.demonstration,
            "camera_offset_mm": np.round(d[:3, 3] * 1e3, 4).tolist(),
            "camera_offset_deg": round(float(np.rad2deg(Rotation.from_matrix(d[:3, :3]).magnitude())), 4),
            "remount_mm": np.round(self.remount[:3, 3] * 1e3, 4).tolist(),
            "remount_deg": round(float(np.rad2deg(Rotation.from_matrix(self.remount[:3, :3]).magnitude())), 4),
            "intrinsics_true": np.round(self.K[[0, 1, 0, 1], [0, 1, 2, 2]], 4).tolist(),
            "depth_scale": round(self.depth_scale, 6),
            "light": {k: (np.round(v, 4).tolist() if isinstance(v, (list, np.ndarray)) else v)
                      for k, v in self.light.items()},
            "exposure": round(self.exposure, 4), "gain": round(self.gain, 4),
            "white_balance": np.round(self.white_balance, 4).tolist(),
            "white_balance_gains": np.round(self.white_balance_gains(), 4).tolist(),
            "blur_sigma_px": round(self.blur_sigma, 4), "image_latency_s": round(self.image_latency, 4),
            "table": {"texture": self.table_texture, "colour": self.table_colour.astype(int).tolist()},
            "distractors": self.distractors,
        }

