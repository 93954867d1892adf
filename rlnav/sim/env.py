"""The Gymnasium navigation env: pick one of five primitives from a single camera frame."""

from __future__ import annotations

import copy
import gc
import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, SupportsFloat

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rlnav.sim.camera import NYU_KINECT_HFOV_DEG, Camera, CameraSpec, Frame, Scene
from rlnav.sim.clearance import MAP_CLIP_M, egocentric_map
from rlnav.sim.physics import Simulator
from rlnav.sim.prefetch import WorldPrefetcher
from rlnav.sim.primitives import DEFAULT_PRIMITIVES, PrimitiveSet, max_dispersion_set
from rlnav.sim.settings import env_settings
from rlnav.sim.topdown import draw_topdown
from rlnav.world.config import ConfigError, FamilyConfig, load_family
from rlnav.world.families import generate_world
from rlnav.world.route import GOAL_AHEAD_M as GOAL_AHEAD_M  # re-exported: the env's constant
from rlnav.world.route import GOAL_MAX_M, goal_vector
from rlnav.world.world import World

ROAM_STEPS = 60  # roam episodes fly this many steps unless max_steps says otherwise
# Worlds large and open enough to roam as the paper flew (its untextured building): a flight
# there is not ended by the route's end, and flies this many steps (500 m) unless max_steps
# says otherwise, so that a good policy is bounded by itself, not by the world.
OPEN_ROAM_STEPS = {"building": 1000}
GOAL_TOLERANCE_M = 0.4  # success within this arc length of the route's end
WORLD_CACHE_SIZE = 32  # generated worlds kept per env
# Resets between full garbage collections. The worlds an env leaves behind hold reference
# cycles that only a full collection frees, and Python runs one rarely: 8 subprocess envs grew
# 10.5% in 1,000,000 steps (rlnav bench soak) until one ran; a gc.collect() every 256 resets
# keeps an env flat (a few ms each).
COLLECT_EVERY = 256
START_JITTER = (0.1, 0.15)  # lateral metres, heading radians


class InvalidActionError(ValueError):
    """An action outside the env's action space."""


@dataclass(frozen=True)
class PrivilegedView:
    """The state a privileged policy (the expert, the route follower) reads instead of images.

    Attributes:
        world: the map and the route. pose: (x, y, heading) m and rad. s: arc length along the
        route, m. primitives, commit_length: the action set and metres flown per step.
        time_s: simulated time (moving obstacles' positions depend on it).
    """

    world: World
    pose: np.ndarray
    s: float
    primitives: PrimitiveSet
    commit_length: float
    time_s: float


def in_one_thread(env_class: Callable[..., gym.Env], **kwargs: Any) -> gym.Env:
    """``env_class(**kwargs)`` with OpenCV's thread pool held to one thread, for an env in a
    worker process: several workers each with a pool of one thread per core oversubscribe the
    cores, as torch's threads do (the passability planner and resizing run in OpenCV)."""
    cv2.setNumThreads(1)
    return env_class(**kwargs)


def letterbox(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """``img`` scaled to fit (height, width) keeping its aspect ratio, centred on grey."""
    h, w = img.shape[:2]
    scale = min(height / h, width / w)
    nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
    interp = cv2.INTER_NEAREST if scale >= 1 else cv2.INTER_AREA
    resized = cv2.resize(img, (nw, nh), interpolation=interp)
    out = np.full((height, width, 3), 236, np.uint8)
    top, left = (height - nh) // 2, (width - nw) // 2
    out[top : top + nh, left : left + nw] = resized
    return out


class NavEnv(gym.Env):
    """Obstacle avoidance from one camera along a route through a generated pymunk world.

    ## Description
    A disc robot (radius 0.26 m, camera 1 m above the floor) flies along a route through a world
    of a family (corridor, office, clutter, mixed). Each step it picks one of the motion
    primitives of Yang et al. (left turn, left forward, straight, right forward, right turn),
    flies its first ``commit_length`` metres with a tracker in pymunk physics and sees a new
    frame, re-planning from every image as the paper's quadrotor did.

    ## Action Space
    ``Discrete(n)`` (n = 5 by default), ordered leftmost first: see
    :class:`rlnav.sim.primitives.Primitive`.

    ## Observation Space
    ``rgb`` (H, W, 3) uint8 by default; with several ``obs_keys`` a ``Dict`` of any of
    ``rgb``, ``depth`` (H, W, 1) float32 metres in [0, max range] and ``normal`` (H, W, 3)
    float32 unit vectors in the camera frame (OpenCV axes: x right, y down, z forward), and
    the privileged ``map`` (H, W, 1) float32: the static obstacles' clearance (m, clipped at
    2) around the robot, 0.1 m a pixel, the robot at the bottom centre facing up
    (:func:`rlnav.sim.clearance.egocentric_map`; what a privileged-state policy reads, never a
    camera policy). With ``goal=True`` the Dict also holds ``goal`` (2,) float32: the distance
    (m) and the bearing (rad, positive to the left) of the route point 2 m ahead of the robot,
    as Habitat's PointGoal GPS+compass sensor gives.

    ## Tasks
    ``route`` (default): reach the route's end. ``roam`` (the paper's flight test): fly
    ``max_steps`` steps without a goal; the score is the distance flown before the first
    collision and the clearance kept. In a ``building`` world a flight lasts 1,000 steps
    (500 m) by default and only a collision or the limit ends it; in the other families' closed,
    short worlds it lasts 60 steps and reaching the route's end stops it unhurt (truncated, a
    success).

    ## Rewards
    ``progress`` (metres gained along the route's arc length; in ``roam`` the metres flown),
    ``collision`` (-10 on contact) and ``time`` (-0.01 a step), each term reported in
    ``info["reward_terms"]``.

    ## Starting State
    The route's start, heading along it, jittered by up to 0.1 m sideways and 0.15 rad.

    ## Episode End
    Termination: a collision (pymunk contact with any obstacle), or (``route``) success: within
    0.4 m of the route's end. Truncation: ``max_steps`` steps. ``info["is_success"]`` (read by
    stable-baselines3's ``Monitor`` and rl-zoo3) is True at the end of a successful episode: the
    route's end reached, or in ``roam`` all steps flown without a collision.

    ## Arguments
    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | family | str or path | "corridor" | world family name or a family YAML file |
    | split | str | "train" | which seed range worlds come from: train, val or test |
    | size | (int, int) | (64, 80) | image height and width, pixels |
    | fov | float | 63.3 | horizontal field of view, degrees (NYUv2's Kinect) |
    | obs_keys | str or list | "rgb" | one key for a Box, a list for a Dict |
    | commit_length | float | 0.5 | metres flown per step |
    | textures | str | "random" | "random" or "textureless" |
    | moving_obstacles | int | 0 | boxes patrolling across the route |
    | max_steps | int or None | None | None: route 3 x length / commit + 10; roam 60 (building 1k) |
    | primitives | int or PrimitiveSet | 5 | 5: the authors' set; other odd n: max dispersion |
    | info_images | list | () | "depth", "normal", "map" (or "rgb") to add to ``info`` |
    | collision_penalty | float | 10.0 | subtracted on a collision |
    | time_cost | float | 0.01 | subtracted every step |
    | task | str | "route" | "route" or "roam" |
    | goal | bool | False | add the ``goal`` observation (makes the observation a Dict) |
    | num_worlds | int or None | None | None: every world of the split; N: its first N worlds |
    | render_size | (int, int) | (240, 320) | ``render()`` height and width, pixels (fixed) |
    | render_view | str | "topdown" | "topdown", "camera" (the robot's RGB) or "both" |
    | prefetch_worlds | int | 0 | worlds made ahead in a background thread while the env idles |

    ``prefetch_worlds`` changes no episode: the seeds are those the next resets will draw. It
    pays where the env idles between calls while other processes compute (a vector env's
    worker while the learner trains); in the learner's own process its thread would compete
    for the interpreter.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        family: str = "corridor",
        split: str = "train",
        size: Sequence[int] = (64, 80),
        fov: float = NYU_KINECT_HFOV_DEG,
        obs_keys: str | Sequence[str] = "rgb",
        commit_length: float = 0.5,
        textures: str = "random",
        moving_obstacles: int = 0,
        max_steps: int | None = None,
        primitives: int | PrimitiveSet = 5,
        info_images: Sequence[str] = (),
        collision_penalty: float = 10.0,
        time_cost: float = 0.01,
        render_mode: str | None = None,
        task: str = "route",
        goal: bool = False,
        num_worlds: int | None = None,
        render_size: Sequence[int] = (240, 320),
        render_view: str = "topdown",
        prefetch_worlds: int = 0,
    ) -> None:
        self.config: FamilyConfig = load_family(family)
        keys = [obs_keys] if isinstance(obs_keys, str) else obs_keys
        s = self.settings = env_settings(
            split=split, size=size, fov=fov, obs_keys=keys, commit_length=commit_length,
            textures=textures, moving_obstacles=moving_obstacles, max_steps=max_steps,
            primitives=primitives if not isinstance(primitives, PrimitiveSet) else 5,
            info_images=info_images, collision_penalty=collision_penalty, time_cost=time_cost,
            render_mode=render_mode, task=task, goal=goal, num_worlds=num_worlds,
            render_size=render_size, render_view=render_view, prefetch_worlds=prefetch_worlds,
        )
        self.split = s.split
        self.seeds = self.config.splits[s.split]
        # bounds that depend on another argument: the split's size, the primitives' length
        if s.num_worlds is not None:
            if s.num_worlds > len(self.seeds):
                raise ConfigError(
                    f"NavEnv: key 'num_worlds' = {s.num_worlds} is out of range; expected int "
                    f"in [1, {len(self.seeds)}] (the {s.split} split's size) or None"
                )
            self.seeds = range(self.seeds.start, self.seeds.start + s.num_worlds)
        self.task = s.task
        self.goal = s.goal
        self.render_size = (s.render_size[0], s.render_size[1])
        self.render_view = s.render_view
        self.obs_keys = tuple(s.obs_keys)
        self.dict_obs = not isinstance(obs_keys, str) or self.goal
        self.info_images = tuple(s.info_images)
        self.textured = s.textures == "random"
        self.render_mode = s.render_mode
        if isinstance(primitives, PrimitiveSet):
            self.primitives = primitives
        elif s.primitives % 2 == 0:
            raise ConfigError(
                f"NavEnv: key 'primitives' = {s.primitives} is not valid; expected an odd "
                "number (straight and mirrored pairs)"
            )
        elif s.primitives == 5:
            self.primitives = DEFAULT_PRIMITIVES
        else:
            self.primitives = max_dispersion_set(s.primitives)
        shortest = min(self.primitives.length(k) for k in range(len(self.primitives)))
        if s.commit_length > shortest:
            raise ConfigError(
                f"NavEnv: key 'commit_length' = {s.commit_length:g} is out of range; expected "
                f"float in (0, {shortest:g}] (the primitives' length)"
            )
        self.moving_obstacles = s.moving_obstacles
        h, w = s.size
        self.camera = Camera(CameraSpec(height=h, width=w, hfov_deg=s.fov))
        self.commit_length = s.commit_length
        self.max_steps_arg = s.max_steps
        self.collision_penalty = s.collision_penalty
        self.time_cost = s.time_cost
        self.action_space: spaces.Discrete = spaces.Discrete(len(self.primitives))
        max_depth = self.camera.spec.max_depth_m
        boxes: dict[str, spaces.Box] = {
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": spaces.Box(0.0, max_depth, (h, w, 1), np.float32),
            "normal": spaces.Box(-1.0, 1.0, (h, w, 3), np.float32),
            "map": spaces.Box(0.0, MAP_CLIP_M, (h, w, 1), np.float32),
        }
        goal_box = spaces.Box(
            np.array([0.0, -math.pi], np.float32), np.array([GOAL_MAX_M, math.pi], np.float32)
        )
        members: dict[str, spaces.Space] = {k: boxes[k] for k in self.obs_keys}
        if self.goal:
            members["goal"] = goal_box
        self.observation_space = (
            spaces.Dict(members)
            if self.dict_obs
            else boxes[self.obs_keys[0]]
        )
        self._worlds: OrderedDict[int, tuple[World, Scene]] = OrderedDict()
        self.prefetch_worlds = s.prefetch_worlds
        self._prefetcher: WorldPrefetcher[tuple[World, Scene]] | None = None
        self.world: World | None = None
        self._sim: Simulator | None = None
        self._frame: Frame | None = None
        self._map = np.zeros((0, 0, 1), np.float32)  # the last map observation
        self._resets = 0

    # -- world management ------------------------------------------------------------------
    def _world(self, seed: int) -> tuple[World, Scene]:
        if seed in self._worlds:
            self._worlds.move_to_end(seed)
            return self._worlds[seed]
        entry = self._prefetcher.take(seed) if self._prefetcher is not None else None
        if entry is None:
            entry = self._generate(seed)
        self._worlds[seed] = entry
        if len(self._worlds) > WORLD_CACHE_SIZE:
            self._worlds.popitem(last=False)
        return entry

    def _generate(self, seed: int) -> tuple[World, Scene]:
        world = generate_world(self.config, seed, self.textured, self.moving_obstacles)
        return world, Scene(world)

    def _prefetch(self) -> None:
        # The world seeds the next resets will draw, read off a copy of the generator (a reset
        # draws the seed and two jitters; steps draw nothing), to be made while the env idles.
        peek = copy.deepcopy(self.np_random)
        upcoming = []
        for _ in range(self.prefetch_worlds):
            upcoming.append(self.seeds.start + int(peek.integers(len(self.seeds))))
            peek.uniform(-START_JITTER[0], START_JITTER[0])
            peek.uniform(-START_JITTER[1], START_JITTER[1])
        if self._prefetcher is None:
            self._prefetcher = WorldPrefetcher(self._generate)
        self._prefetcher.want([s for s in upcoming if s not in self._worlds])

    def close(self) -> None:
        """Stop generating worlds ahead (see ``prefetch_worlds``)."""
        if self._prefetcher is not None:
            self._prefetcher.close()
            self._prefetcher = None
        super().close()

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode in a world of the split (``options={"world_seed": N}`` picks one)."""
        if self._prefetcher is not None:
            self._prefetcher.enter()
        try:
            return self._reset(seed, options)
        finally:
            if self._prefetcher is not None:
                self._prefetcher.leave()

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Fly the chosen primitive for ``commit_length`` metres and observe again."""
        if self._prefetcher is None:
            return self._step(action)
        self._prefetcher.enter()
        try:
            return self._step(action)
        finally:
            self._prefetcher.leave()

    def _reset(
        self, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self._resets += 1
        if self._resets % COLLECT_EVERY == 0:  # the cycles of the worlds left behind
            gc.collect()
        options = options or {}
        if "world_seed" in options:
            world_seed = int(options["world_seed"])
            if world_seed not in self.seeds:
                raise ConfigError(
                    f"NavEnv: world_seed {world_seed} is outside the {self.split} "
                    f"split [{self.seeds.start}, {self.seeds.stop})"
                )
        else:
            world_seed = self.seeds.start + int(self.np_random.integers(len(self.seeds)))
        self.world, self._scene = self._world(world_seed)
        self._sim = Simulator(self.world)
        start = self.world.start_pose()
        lateral = self.np_random.uniform(-START_JITTER[0], START_JITTER[0])
        heading = self.np_random.uniform(-START_JITTER[1], START_JITTER[1])
        pose = start + np.array(
            [-math.sin(start[2]) * lateral, math.cos(start[2]) * lateral, heading]
        )
        self._sim.reset(pose)
        if self._sim.clearance() < 0.05:
            self._sim.reset(start)
        self._s, _ = self.world.route.project(self._sim.pose[:2], s_hint=0.0)
        self._steps = 0
        self._last_action: int | None = None
        self._history = [self._sim.pose[:2].copy()]
        if self.max_steps_arg is not None:
            self._max_steps = self.max_steps_arg
        elif self.task == "roam":
            self._max_steps = OPEN_ROAM_STEPS.get(self.world.family, ROAM_STEPS)
        else:
            self._max_steps = math.ceil(3 * self.world.route.length / self.commit_length) + 10
        if self.prefetch_worlds and "world_seed" not in options:
            self._prefetch()
        obs = self._observe()
        return obs, self._info({"progress": 0.0, "collision": 0.0, "time": 0.0}, False)

    def _step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._sim is None or self.world is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = self._check_action(action)
        sim, route = self._sim, self.world.route
        flight = sim.fly(self.primitives, a, self.commit_length)
        s_new, _ = route.project(sim.pose[:2], s_hint=self._s)
        terms = {
            "progress": flight.distance if self.task == "roam" else s_new - self._s,
            "collision": -self.collision_penalty if flight.collided else 0.0,
            "time": -self.time_cost,
        }
        self._s = s_new
        self._steps += 1
        self._last_action = a
        self._history.extend(flight.trajectory)
        if self.task == "route":
            success = (not flight.collided) and s_new >= route.length - GOAL_TOLERANCE_M
            terminated = flight.collided or success
            truncated = (not terminated) and self._steps >= self._max_steps
        else:  # roam: in a closed, short world the route's end also ends the flight, unhurt
            terminated = flight.collided
            open_floor = self.world.family in OPEN_ROAM_STEPS
            at_end = not open_floor and s_new >= route.length - GOAL_TOLERANCE_M
            truncated = (not terminated) and (self._steps >= self._max_steps or at_end)
            success = truncated
        obs = self._observe()
        info = self._info(terms, success)
        info["distance"] = flight.distance
        return obs, float(sum(terms.values())), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An ``rgb_array`` of ``render_size``: the top view (map, route, robot, primitives with
        the chosen one in red, history), the camera's RGB, or both side by side."""
        if self.render_mode != "rgb_array" or self._sim is None or self.world is None:
            return None
        return self.view()

    def view(self, kind: str | None = None) -> np.ndarray:
        """The ``render_size`` image ``render()`` gives, for ``kind`` (default ``render_view``)."""
        if self._sim is None or self.world is None:
            raise gym.error.ResetNeeded("call reset() before view()")
        kind = kind or self.render_view
        h, w = self.render_size
        if kind == "both":
            left = self._panel("camera", h, w // 2)
            return np.concatenate([left, self._panel("topdown", h, w - w // 2)], axis=1)
        return self._panel(kind, h, w)

    def _panel(self, kind: str, h: int, w: int) -> np.ndarray:
        assert self._sim is not None and self.world is not None
        if kind == "camera":
            img = self.frame.rgb
            if "rgb" not in self.obs_keys:  # the frame holds no colour: render it for the view
                img = self.camera.render(self._scene, self._sim.pose, rgb=True).rgb
        else:
            img = draw_topdown(
                self.world,
                self._sim.pose,
                self.primitives,
                self._last_action,
                np.array(self._history),
                self._sim.time,
                size=max(w, 64),
            )
        return letterbox(img, h, w)

    def privileged_view(self) -> PrivilegedView:
        """What a privileged policy may read: the world (map and route), the pose, the route
        position, the primitives and the sim time. Learned policies never get it."""
        if self._sim is None or self.world is None:
            raise gym.error.ResetNeeded("call reset() first")
        return PrivilegedView(
            self.world, self._sim.pose.copy(), self._s, self.primitives, self.commit_length,
            self._sim.time,
        )

    @property
    def frame(self) -> Frame:
        """The last rendered frame: RGB, depth and normals (camera buffers; copy to keep)."""
        if self._frame is None:
            raise gym.error.ResetNeeded("call reset() before reading frame")
        return self._frame

    @property
    def pose(self) -> np.ndarray:
        """The robot's (x, y, heading) in metres and radians."""
        if self._sim is None:
            raise gym.error.ResetNeeded("call reset() first")
        return self._sim.pose

    @property
    def route_s(self) -> float:
        """The robot's arc length along the route, metres."""
        return self._s

    # -- helpers ---------------------------------------------------------------------------
    def _check_action(self, action: Any) -> int:
        value = np.asarray(action)
        if value.size == 1 and np.issubdtype(value.dtype, np.integer):
            a = int(value.reshape(()))
            if self.action_space.contains(a):
                return a
        raise InvalidActionError(
            f"you passed the invalid action `{action!r}`; the action space is "
            f"`Discrete({self.action_space.n})` (0 = leftmost primitive ... "
            f"{self.action_space.n - 1} = rightmost)"
        )

    def _observe(self) -> Any:
        assert self._sim is not None
        self._scene.set_time(self._sim.time)
        frame = self.camera.render(self._scene, self._sim.pose, rgb="rgb" in self.obs_keys)
        self._frame = frame
        images = {"rgb": frame.rgb, "depth": frame.depth[..., None], "normal": frame.normal}
        if "map" in self.obs_keys or "map" in self.info_images:
            assert self.world is not None
            h, w = frame.depth.shape
            images["map"] = self._map = egocentric_map(self.world, self._sim.pose, h, w)
        if self.dict_obs:
            obs = {k: images[k].copy() for k in self.obs_keys}
            if self.goal:
                obs["goal"] = self.goal_vector()
            return obs
        return images[self.obs_keys[0]].copy()

    def goal_vector(self) -> np.ndarray:
        """(distance m, bearing rad left-positive) of the route point 2 m ahead, float32 (2,)."""
        assert self._sim is not None and self.world is not None
        return goal_vector(self.world.route, self._s, self._sim.pose)

    def _info(self, terms: dict[str, float], success: bool) -> dict[str, Any]:
        assert self._sim is not None and self.world is not None
        info: dict[str, Any] = {
            "pose": self._sim.pose,
            "s": self._s,
            "route_length": self.world.route.length,
            "route_progress": self._s / self.world.route.length,
            "clearance": self._sim.clearance(),
            "collided": self._sim.collided,
            "success": success,
            "is_success": success,
            "task": self.task,
            "world_seed": self.world.seed,
            "family": self.world.family,
            "time_s": self._sim.time,
            "reward_terms": dict(terms),
        }
        for key in self.info_images:
            frame = self.frame
            if key == "map":
                info[key] = self._map.copy()
            elif key == "rgb":
                info[key] = frame.rgb.copy()
            else:
                info[key] = (frame.depth if key == "depth" else frame.normal).copy()
        return info
