"""Realism profiles as data: how imperfect the simulated cell is (robots/data/realism/NAME.yaml, or a user's file),
read and checked key by key, with the source each file names for its numbers; and what a bank records of the
profile it was recorded under. `robots/sim/realism.py: Realism` draws one episode's values from a profile.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from robots.errors import CompservoError
from robots.sim.stereo_depth import StereoDepthModel


PROFILE_DIR = Path(__file__).resolve().parent.parent / "data" / "realism"
PROFILES = ("ideal", "realistic", "plain", "harsh")
DEFAULT_PROFILE = "realistic"

# TinyRenderer's light in the ideal world (the values every bank before the profiles was rendered with).
NOMINAL_LIGHT_DIRECTION = (0.4, -0.3, 1.0)
NOMINAL_LIGHT = dict(lightDirection=list(NOMINAL_LIGHT_DIRECTION), shadow=1, lightAmbientCoeff=0.55,
                     lightDiffuseCoeff=0.45, lightSpecularCoeff=0.05)
TABLE_TEXTURES = ("speckle", "wood", "noise")
OBJECT_TEXTURES = ("speckle", "wood", "plain")

# sRGB colour of a black body (CIE 1931 2°, D65 white, normalised to its largest channel), from M. Charity,
# "What color is a blackbody?" (vendian.org, 2001); interpolated linearly in between.
_BLACKBODY_K = (2500, 3000, 3500, 4000, 4500, 5000, 5500, 6000, 6500, 7000)
_BLACKBODY_RGB = ((255, 159, 70), (255, 180, 107), (255, 196, 137), (255, 209, 163), (255, 219, 186),
                  (255, 228, 206), (255, 236, 224), (255, 243, 239), (255, 249, 253), (245, 243, 255))


def blackbody_rgb(kelvin: float) -> np.ndarray:
    """(3,) light colour in [0, 1] of a black body at `kelvin`."""
    rgb = np.array([np.interp(kelvin, _BLACKBODY_K, [c[i] for c in _BLACKBODY_RGB]) for i in range(3)])
    return rgb / rgb.max()


# --- the profile -------------------------------------------------------------------------------------------------
Range = tuple[float, float]


@dataclass(frozen=True)
class ColourProfile:
    full_well_e: float = 0.0               # 0: no sensor noise
    read_noise_e: float = 0.0
    gain: Range = (1.0, 1.0)
    exposure: Range = (1.0, 1.0)
    white_balance: float = 0.0             # residual of auto white balance: per-channel gain drawn from 1 ± this
    blur_sigma_px: Range = (0.0, 0.0)
    native_focal_px: float = 0.0           # the sensor's focal length in its own pixels; 0: frame pixels are native
    latency_s: Range = (0.0, 0.0)          # capture to delivery of a frame, drawn per episode (robots/sim/arm.py)


@dataclass(frozen=True)
class LightingProfile:
    direction_cone_deg: float = 0.0        # light direction within this cone around the nominal one
    colour_temperature_k: Range = (0.0, 0.0)   # (0, 0): white light
    ambient: Range = (0.55, 0.55)
    diffuse: Range = (0.45, 0.45)
    specular: Range = (0.05, 0.05)
    shadows: bool = True


@dataclass(frozen=True)
class CalibrationProfile:
    mount_translation_mm: float = 0.0      # per robot: true mount = nominal · offset, std per axis
    mount_rotation_deg: float = 0.0
    remount_translation_mm: float = 0.0    # per episode on top (taken off and put back since the demos)
    remount_rotation_deg: float = 0.0
    focal_error: float = 0.0               # per robot: relative std of fx, fy
    principal_point_px: float = 0.0        # per robot: std of cx, cy


@dataclass(frozen=True)
class ActuationProfile:
    repeatability_mm: dict = field(default_factory=dict)   # robot -> ISO 9283 pose repeatability RP
    latency_s: float = 0.0                                  # command latency


@dataclass(frozen=True)
class SceneProfile:
    table: str = "speckle"                 # "speckle" (fixed texture), "varied" (drawn per episode), "plain"
    table_colour_jitter: float = 0.0       # grey levels per channel, drawn per episode
    objects: str = "speckle"               # shape surfaces: "speckle", "wood" (grain) or "plain"
    distractors: tuple[int, int] = (0, 0)  # how many, drawn per episode (never in demos)
    fixture_position_jitter_m: float = 0.01
    fixture_yaw_jitter_deg: float = 5.0
    friction: Range = (0.8, 0.8)           # shape lateral friction
    mass_kg: Range = (0.05, 0.05)


@dataclass(frozen=True)
class RealismProfile:
    name: str
    description: str = ""
    depth: StereoDepthModel | None = None
    colour: ColourProfile = ColourProfile()
    lighting: LightingProfile = LightingProfile()
    calibration: CalibrationProfile = CalibrationProfile()
    actuation: ActuationProfile = ActuationProfile()
    scene: SceneProfile = SceneProfile()
    source: str = ""                        # the file it was read from
    sources: dict = field(default_factory=dict, compare=False)   # "section.key" -> the file's comment on it

    def values(self) -> dict:
        """The profile's numbers as plain data (what its hash covers)."""
        d = dataclasses.asdict(self)
        for k in ("name", "source", "sources", "description"):
            d.pop(k)
        return d

    def key(self) -> str:
        values = self.values()
        for (section, name), default in _HASHED_WHEN_SET.items():
            if values.get(section) is not None and values[section][name] == default:
                del values[section][name]
        return hashlib.sha1(json.dumps(values, sort_keys=True).encode()).hexdigest()[:12]

    def scaled(self, **factors) -> RealismProfile:
        """A copy with one factor changed, for `bench realism` (see there); never used by the method."""
        p = self
        if "depth_noise" in factors and p.depth is not None:
            p = dataclasses.replace(p, depth=dataclasses.replace(p.depth, subpixel_rms=p.depth.subpixel_rms
                                                                  * factors.pop("depth_noise")))
        if "distractors" in factors:
            n = int(factors.pop("distractors"))
            p = dataclasses.replace(p, scene=dataclasses.replace(p.scene, distractors=(n, n)))
        if factors:
            raise CompservoError(f"unknown realism factor(s) {sorted(factors)}")
        return dataclasses.replace(p, name=f"{self.name}*")


# Keys added after banks were recorded: hashed only when set, so a profile that leaves them at their default (ideal)
# keeps its key and its banks.
_HASHED_WHEN_SET = {("colour", "native_focal_px"): 0.0, ("colour", "latency_s"): (0.0, 0.0),
                    ("depth", "scale_error"): 0.0}
_SECTIONS = {"depth": StereoDepthModel, "colour": ColourProfile, "lighting": LightingProfile,
             "calibration": CalibrationProfile, "actuation": ActuationProfile, "scene": SceneProfile}
_CHOICES = {("scene", "table"): ("speckle", "varied", "plain"), ("scene", "objects"): OBJECT_TEXTURES}
_PROBABILITIES = {"dark_invalid", "specular_invalid"}


def profile_path(name_or_path: str | Path) -> Path:
    """robots/data/realism/NAME.yaml for a shipped profile's name, else the path itself."""
    text = str(name_or_path)
    if text in PROFILES:
        return PROFILE_DIR / f"{text}.yaml"
    path = Path(text).expanduser()
    if path.suffix not in (".yaml", ".yml"):
        raise CompservoError(f"unknown realism profile '{text}'; choose one of: {', '.join(PROFILES)}, or give the "
                             f"path of a .yaml profile file")
    if not path.is_file():
        raise CompservoError(f"realism profile file {path} not found")
    return path


def load_profile(name_or_path: str | Path | RealismProfile) -> RealismProfile:
    """A shipped profile by name or a user's profile file; every key checked (one error naming file and key)."""
    if isinstance(name_or_path, RealismProfile):
        return name_or_path
    path = profile_path(name_or_path)
    text = path.read_text()
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as e:
        raise CompservoError(f"realism profile {path} is not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise CompservoError(f"realism profile {path}: expected a mapping of sections at the top level")
    unknown = set(data) - set(_SECTIONS) - {"name", "description"}
    if unknown:
        raise CompservoError(f"realism profile {path}: unknown key '{sorted(unknown)[0]}'; known sections: "
                             f"{', '.join(_SECTIONS)}")
    kwargs = {"name": str(data.get("name", path.stem)), "description": str(data.get("description", "")).strip()}
    for section, cls in _SECTIONS.items():
        body = data.get(section)
        if body is None:
            continue
        if not isinstance(body, dict):
            raise CompservoError(f"realism profile {path}: '{section}' must be a mapping of keys to values")
        kwargs[section] = _section(path, section, cls, body)
    return RealismProfile(**kwargs, source=str(path), sources=_comments(text))


def _section(path: Path, section: str, cls, body: dict):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(body) - set(fields)
    if unknown:
        raise CompservoError(f"realism profile {path}: unknown key '{section}.{sorted(unknown)[0]}'; known: "
                             f"{', '.join(fields)}")
    missing = [n for n, f in fields.items() if n not in body and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise CompservoError(f"realism profile {path}: '{section}' lacks key '{section}.{missing[0]}'")
    values = {}
    for name, value in body.items():
        where = f"realism profile {path}: key '{section}.{name}'"
        if (section, name) in _CHOICES:
            if value not in _CHOICES[(section, name)]:
                raise CompservoError(f"{where} is '{value}'; choose one of: {', '.join(_CHOICES[(section, name)])}")
        elif isinstance(value, bool) or name == "occlusion_shadow" or name == "shadows":
            if not isinstance(value, bool):
                raise CompservoError(f"{where} must be true or false, got {value!r}")
        elif isinstance(value, dict):
            for k, v in value.items():
                _number(f"{where}.{k}", v)
            value = {str(k): float(v) for k, v in value.items()}
        elif isinstance(value, list):
            if len(value) != 2:
                raise CompservoError(f"{where} must be a range [low, high], got {value!r}")
            lo, hi = (_number(where, v) for v in value)
            if lo > hi:
                raise CompservoError(f"{where} is a range whose low end {lo:g} exceeds its high end {hi:g}")
            value = (int(lo), int(hi)) if name == "distractors" else (lo, hi)
        else:
            value = _number(where, value)
            if name in _PROBABILITIES and value > 1:
                raise CompservoError(f"{where} is a probability; it must lie in [0, 1], got {value:g}")
            if name == "edge_band_px":
                value = int(value)
        values[name] = value
    try:
        return cls(**values)
    except TypeError as e:
        raise CompservoError(f"realism profile {path}: section '{section}': {e}") from None


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise CompservoError(f"{where} must be a number, got {value!r}")
    if value < 0:
        raise CompservoError(f"{where} must not be negative, got {value:g}")
    return float(value)


def _comments(text: str) -> dict[str, str]:
    """"section.key" -> the comments written on and just above its line (the profile's sources)."""
    out, section, pending = {}, None, []
    for line in text.splitlines():
        m = re.match(r"^(\s*)([A-Za-z_]+):(.*)$", line)
        comment = line.split("#", 1)[1].strip() if "#" in line else ""
        if m is None:
            if comment:
                pending.append(comment)
            continue
        indent, key = len(m.group(1)), m.group(2)
        if indent == 0:
            if section and pending:
                out.setdefault(section, " ".join(pending))
            section, pending = key, []
            if comment:
                out[section] = comment
            continue
        if pending and section and not any(k.startswith(f"{section}.") for k in out):
            out.setdefault(section, " ".join(pending))   # comments opening a section are about the section
            pending = []
        text_here = " ".join(pending + ([comment] if comment else []))
        if text_here and section:
            out[f"{section}.{key}"] = text_here
        pending = []
    return out


# --- one episode's draws -----------------------------------------------------------------------------------------


def profile_tag(realism: str | RealismProfile) -> str:
    """A shipped profile's name; for a user's profile file, its name and the hash of its numbers (the folder of
    the banks and goals recorded under it)."""
    p = load_profile(realism)
    shipped = p.name in PROFILES and Path(p.source) == PROFILE_DIR / f"{p.name}.yaml"
    return p.name if shipped else f"{p.name}-{p.key()}"


def bank_realism(profile: RealismProfile) -> dict:
    """What a bank records of the world its demos were taken in (bank.json "realism")."""
    return {"name": profile.name, "key": profile.key()}
