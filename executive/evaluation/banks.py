"""Banks recorded on first use by the scripted expert: the default banks (`run` without `--bank`), evaluation banks,
the selection benchmark's bank and the test banks all come from `bank_on_first_use`, under
$COMPSERVO_HOME/banks/PROFILE/ (one folder per realism profile, so a run never finds a bank of another world).

A bank records the digest of the code it was recorded by (the expert's, the recorder's and the simulator's, under
its info key "expert"); when that code has changed since, the bank is recorded again, so that a default bank never
keeps demonstrations the current expert and simulator would not make; so is a bank recorded under an older version
of its realism profile (the profile's numbers changed).
"""
from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path

from executive.context import open_bank
from executive.evaluation.recording import record_bank, recording_digest
from executive.evaluation.seeds import (DEFAULT_BANK_SEED, DEFAULT_SHAPE_BANK_SEEDS, MULTI_OBJECT_BANK_SEED,
                                        SELECTION_BENCH_BANK_SEED, TEST_BANK_SEED, check)
from robots.errors import CompservoError
from robots.paths import home_dir
from robots.sim.profiles import DEFAULT_PROFILE, RealismProfile, bank_realism, load_profile, profile_tag
from robots.sim.scene_config import demo_scene
from robots.sim.shapes import SHAPES
from robots.sim.tasks import make_env
from skills.memory import Bank, Demonstration
from skills.memory.demo_file import read_header


log = logging.getLogger(__name__)

DEFAULT_BANK_DEMOS = 10
ProgressFactory = Callable[[int, str], object]      # (total, description) -> a tqdm-like bar


def banks_dir(realism: str | RealismProfile = DEFAULT_PROFILE) -> Path:
    """$COMPSERVO_HOME/banks/PROFILE: a user's profile file gets its name and the hash of its numbers."""
    return home_dir() / "banks" / profile_tag(realism)


def bank_on_first_use(folder: Path, task: str, robot: str, demos: int, seeds: int | Mapping[str, int],
                      realism: str | RealismProfile = DEFAULT_PROFILE, scene: dict | None = None,
                      progress_factory: ProgressFactory | None = None, description: str = "") -> Path:
    """`folder` holding `demos` expert demonstrations, recorded (or topped up) when it holds fewer.

    `seeds` is the first expert seed (demos of the scene's own target), or a first seed per shape for `demos` demos
    of each shape, each on its own demo scene (robots.sim.scenes.demo_scene). A bank of an older expert is
    recorded again from scratch.
    """
    folder = Path(folder)
    bank = Bank(folder)
    info = bank.info() or {}
    if len(bank) and info.get("expert") != recording_digest():
        log.warning("bank %s was recorded by another version of the scripted expert or the simulator: recording it "
                    "again", folder)
        shutil.rmtree(folder)
        bank = Bank(folder)
    elif len(bank) and info.get("realism") != bank_realism(load_profile(realism)):
        # The profile's numbers changed since (its folder is named after it): its world is not that bank's.
        log.warning("bank %s was recorded under another version of realism profile '%s': recording it again",
                    folder, load_profile(realism).name)
        shutil.rmtree(folder)
        bank = Bank(folder)
    # Shapes in name order, as the demo ids are given in recording order.
    per_shape = {k: seeds[k] for k in sorted(seeds)} if isinstance(seeds, Mapping) else {None: seeds}
    have = {shape: _count(bank, shape) for shape in per_shape}
    missing = sum(max(0, demos - n) for n in have.values())
    if not missing:
        return folder
    bar = progress_factory(missing, description or f"recording {folder.name}") if progress_factory else None
    try:
        for shape, first in per_shape.items():
            if have[shape] >= demos:
                continue
            where = dict(scene or {}) if shape is None else demo_scene(task, shape)
            env = make_env(task, robot, realism=realism, **where)
            try:
                record_bank(env, bank, demos - have[shape], first + have[shape], progress=bar)
            finally:
                env.close()
    finally:
        if bar is not None:
            bar.close()
    return folder


def _count(bank: Bank, shape: str | None) -> int:
    if shape is None:
        return len(bank)
    return sum(1 for i in bank.ids if read_header(bank.path(i)).target_object == shape)


def default_bank_dir(task: str, robot: str, realism: str | RealismProfile = DEFAULT_PROFILE,
                     every_shape: bool = False) -> Path:
    """Where `record` writes and `run` looks when no bank is given: TASK_ROBOT, and TASK_ROBOT_shapes (demos of
    every shape) for scenes of several objects."""
    return banks_dir(realism) / f"{task}_{robot}{'_shapes' if every_shape else ''}"


def default_bank(task: str, robot: str, progress_factory: ProgressFactory | None = None,
                 realism: str | RealismProfile = DEFAULT_PROFILE, every_shape: bool = False) -> Path:
    """The default bank: DEFAULT_BANK_DEMOS expert demos (`every_shape`: of each shape, one shape on the table as a
    demonstration is taken; pick and place puts each on its own spot), so a tree can plan for any shape."""
    seeds = dict(DEFAULT_SHAPE_BANK_SEEDS) if every_shape else DEFAULT_BANK_SEED
    return bank_on_first_use(default_bank_dir(task, robot, realism, every_shape), task, robot, DEFAULT_BANK_DEMOS,
                             seeds, realism, progress_factory=progress_factory,
                             description=f"recording the default {task} bank ({load_profile(realism).name})")


def eval_bank(name: str, task: str, robot: str, demos: int, seed: int, realism: str = DEFAULT_PROFILE,
              **scene) -> Path:
    """banks/PROFILE/eval_NAME: `demos` expert demos from bank seed `seed` on."""
    check(seed, "bank")
    return bank_on_first_use(banks_dir(realism) / f"eval_{name}", task, robot, demos, seed, realism, scene)


def multi_object_eval_bank(task: str, robot: str, demos: int, realism: str = DEFAULT_PROFILE) -> Path:
    """`demos` evaluation demos of every shape (robots.sim.scenes.demo_scene), joined into one bank."""
    suffix = "_spots" if task == "pick_and_place" else ""
    parts = [(eval_bank(f"{task}_{robot}_{shape}{suffix}", task, robot, demos, MULTI_OBJECT_BANK_SEED + 500 * k,
                        realism, **demo_scene(task, shape)), demos)
             for k, shape in enumerate(sorted(SHAPES))]
    return combined_bank(f"{task}_{robot}_shapes_{demos}", parts)


def combined_bank(name: str, parts: list[tuple[Path, int]]) -> Path:
    """A bank holding the first n demos of each given bank (copies; the files are small), beside the first; made
    again when its sources were recorded again."""
    folder = Path(parts[0][0]).parent / f"eval_{name}"
    bank = Bank(folder)
    want = sum(n for _, n in parts)
    source = Bank.open(parts[0][0]).info() or {}
    if len(bank) != want or (bank.info() or {}).get("expert") != source.get("expert"):
        for f in folder.glob("demo_*.h5"):
            f.unlink()
        for src, n in parts:
            b = Bank.open(src)
            for demo_id in b.ids[:n]:
                bank.add(b.load(demo_id))
        bank.write_info(**{k: source[k] for k in ("robot_setup", "realism", "expert") if k in source})
    return folder


def open_bank_in_world(folder: str | Path, task: str, robot: str, realism: str | RealismProfile,
                       limit: int | None = None) -> dict[str, Demonstration]:
    """executive.context.open_bank, also checked to have been recorded under the episode's profile (a bank
    without a record predates the profiles: ideal)."""
    demos = open_bank(folder, task, robot, limit)
    profile = load_profile(realism)
    recorded_in = (Bank.open(folder).info() or {}).get("realism", bank_realism(load_profile("ideal")))
    if recorded_in != bank_realism(profile):
        raise CompservoError(f"bank {folder} was recorded under realism profile '{recorded_in['name']}' but the "
                             f"episode runs under '{profile.name}'; pass --realism {recorded_in['name']}, or "
                             f"record a bank under '{profile.name}' (compservo record {task} --robot {robot} "
                             f"--realism {profile.name} --out DIR)")
    return demos


def selection_bank(task: str, robot: str, realism: str = DEFAULT_PROFILE, demos: int = 20,
                   seed: int = SELECTION_BENCH_BANK_SEED, progress_factory: ProgressFactory | None = None) -> Path:
    """`bench selection`'s bank, TASK_ROBOT_selectionN[_SEED], from expert seeds `seed`, `seed` + 1, ..."""
    suffix = "" if seed == SELECTION_BENCH_BANK_SEED else f"_{seed}"
    return bank_on_first_use(banks_dir(realism) / f"{task}_{robot}_selection{demos}{suffix}", task, robot, demos,
                             seed, realism, progress_factory=progress_factory)


def testing_bank(task: str = "shape_sort", robot: str = "iiwa", demos: int = 3, realism: str = DEFAULT_PROFILE,
                 every_shape: bool = False) -> Path:
    """executive.testing's small bank, testing_TASK_ROBOT_N[_shapes], from expert seeds TEST_BANK_SEED on
    (`every_shape`: that many of each shape, 100 seeds apart)."""
    seeds = {shape: TEST_BANK_SEED + 100 * k for k, shape in enumerate(sorted(SHAPES))} if every_shape \
        else TEST_BANK_SEED
    folder = banks_dir(realism) / f"testing_{task}_{robot}_{demos}{'_shapes' if every_shape else ''}"
    return bank_on_first_use(folder, task, robot, demos, seeds, realism)
