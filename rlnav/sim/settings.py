"""NavEnv's arguments, declared as settings (:mod:`rlnav.core.settings`): what each may be.

The env checks its keyword arguments against :class:`EnvSettings` with the same checker family
files and recipes use, and recipes that hand a value to the env (PPO's ``task``,
``image_size``, ``max_steps``) declare it with the env's bounds from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rlnav.core.settings import setting, settings_from
from rlnav.sim.camera import NYU_KINECT_HFOV_DEG
from rlnav.world.config import MAX_SEED, SPLITS

OBS_KEYS = ("rgb", "depth", "normal", "map")  # map: privileged (rlnav.sim.clearance)
TEXTURES = ("random", "textureless")
TASKS = ("route", "roam")
RENDER_VIEWS = ("topdown", "camera", "both")
RENDER_MODES = ("rgb_array",)
MAX_PREFETCH = 64  # worlds generated ahead, at most
# What a 2-core, 24 GiB machine serves: more moving boxes make a step take seconds and memory
# grow without end (pymunk crashed at 100,000), bigger images exceed the memory of a rollout.
MAX_MOVING = 64
MAX_IMAGE_PX = 1024
MAX_EPISODE_STEPS = 100_000
MAX_PRIMITIVES = 63
MAX_COMMIT_M = 10.0  # the primitives' own length bounds it further (NavEnv checks that)


@dataclass(frozen=True)
class EnvSettings:
    """NavEnv's keyword arguments other than the family and a ready-made ``PrimitiveSet``
    (see :class:`rlnav.sim.env.NavEnv` for what each does)."""

    split: str = setting("train", choices=SPLITS, doc="the family's split the worlds come from")
    size: list[int] = setting(
        [64, 80], 8, MAX_IMAGE_PX, "camera image [height, width], px", length=2
    )
    fov: float = setting(NYU_KINECT_HFOV_DEG, 10.0, 170.0, "horizontal field of view, degrees")
    obs_keys: list[str] = setting(
        ["rgb"], doc="observed images", choices=OBS_KEYS, length=(1, len(OBS_KEYS))
    )
    commit_length: float = setting(
        0.5, 0.0, MAX_COMMIT_M, "metres flown per decision", low_open=True
    )
    textures: str = setting("random", choices=TEXTURES, doc="wall appearance")
    moving_obstacles: int = setting(0, 0, MAX_MOVING, "moving boxes per world")
    max_steps: int | None = setting(None, 1, MAX_EPISODE_STEPS, "decisions per episode")
    primitives: int = setting(5, 1, MAX_PRIMITIVES, "motion primitives (odd)")
    info_images: list[str] = setting(
        [], doc="images returned in info", choices=OBS_KEYS, length=(0, len(OBS_KEYS))
    )
    collision_penalty: float = setting(10.0, 0.0, 1e6, "reward lost on a collision")
    time_cost: float = setting(0.01, 0.0, 1e3, "reward lost per decision")
    render_mode: str | None = setting(None, doc="Gymnasium render mode", choices=RENDER_MODES)
    task: str = setting("route", choices=TASKS, doc="fly the route, or roam")
    goal: bool = setting(False, doc="observe the goal: distance m, bearing rad")
    num_worlds: int | None = setting(None, 1, MAX_SEED, "worlds of the split used, from its first")
    render_size: list[int] = setting(
        [240, 320], 16, 4096, "render() image [height, width], px", length=2
    )
    render_view: str = setting("topdown", choices=RENDER_VIEWS, doc="what render() draws")
    prefetch_worlds: int = setting(0, 0, MAX_PREFETCH, "worlds generated ahead in a thread")


def env_settings(**kwargs: Any) -> EnvSettings:
    """NavEnv's arguments checked: a wrong one is a ConfigError ``NavEnv: key 'NAME' = ...``
    that says what is allowed."""
    return settings_from(EnvSettings, kwargs, lambda key: ("NavEnv", key), "an argument of NavEnv")
