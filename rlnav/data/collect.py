"""``rlnav data collect``: render labelled frames at random valid poses of a family's worlds.

Each sample is a window of K frames: a random valid pose, then K - 1 random primitives flown for
the commit length in pymunk physics (K = 1: single frames, as the paper's dataset); each frame's
``action`` is the primitive flown from it to the next (-1 at the window's last frame). Every frame
gets RGB, depth, normals, the cost label (and its five costs), ``safe`` / ``safe@2m`` from the
world's true geometry, the pose, the world seed and the env's ``goal`` observation there
(distance and bearing of the route 2 m ahead); with ``map`` also the env's privileged ``map``
observation (:func:`rlnav.sim.clearance.egocentric_map`), for privileged-state classifiers.
Shard ``i`` is drawn from its own random stream ``(seed, i)``, so a resumed collection writes
exactly what an uninterrupted one would.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeRemainingColumn,
)

from rlnav.core.files import is_temporary
from rlnav.core.settings import bounds
from rlnav.data.format import (
    FIELDS,
    FORMAT,
    VERSION,
    DatasetError,
    complete_shards,
    read_meta,
    remove_partial,
    write_meta,
    write_shard,
)
from rlnav.data.labels import CostParams, Intrinsics, Labeller
from rlnav.data.truth import primitive_safety
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.sim.clearance import egocentric_map
from rlnav.sim.physics import Simulator
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.settings import EnvSettings
from rlnav.world.config import (
    MAX_SEED,
    SPLITS,
    ConfigError,
    checked_real,
    checked_whole,
    load_family,
)
from rlnav.world.families import generate_world
from rlnav.world.route import goal_vector
from rlnav.world.world import ROBOT_RADIUS_M, World

WINDOWS_PER_WORLD = 8  # windows drawn from one world before the next is generated
POSE_TRIES = 200  # rejection-sampling tries for one valid pose
WINDOW_TRIES = 20  # tries for a window whose random walk does not collide
MIN_CLEARANCE_M = 0.05  # a valid pose keeps the disc this far from obstacles
NO_ACTION = -1  # the ``action`` of a window's last frame: nothing was flown from it


MAX_COLLECT_FRAMES = 10**8  # 10^8 frames at 64x80 are 2.5 TB: more is a mistake


@dataclass(frozen=True)
class CollectConfig:
    """What a collection makes (recorded in meta.json; ``--resume`` requires the same)."""

    family: str
    split: str
    frames: int
    seed: int
    window: int = 1
    frames_per_shard: int = 256
    height: int = 64
    width: int = 80
    cost: str = "authors"
    commit_length: float = 0.5
    lateral_m: float = 0.8  # poses lie within this of the route's centreline
    heading_spread_deg: float = 60.0  # and face the route's direction within this
    textured: bool = True
    map: bool = False  # also store the privileged ``map`` observation at each frame's pose

    def recorded(self) -> dict[str, Any]:
        """The settings as ``meta.json`` records them (``map`` only when set, so that a
        dataset collected before the option matches its settings)."""
        settings = asdict(self)
        if not self.map:
            del settings["map"]
        return settings

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ConfigError(
                f"--split {self.split!r} not known; choose one of {', '.join(SPLITS)}"
            )
        for flag, value, low, high in (
            ("--frames", self.frames, 1, MAX_COLLECT_FRAMES),
            ("--seed", self.seed, 0, MAX_SEED),
            ("--window", self.window, 1, 64),
            ("--frames-per-shard", self.frames_per_shard, 1, 1 << 16),
            ("--size height", self.height, *bounds(EnvSettings, "size")),
            ("--size width", self.width, *bounds(EnvSettings, "size")),
        ):
            checked_whole(flag, value, low, high)
        if self.frames_per_shard < self.window:
            raise ConfigError(
                f"--frames-per-shard ({self.frames_per_shard}) must hold a --window "
                f"({self.window})"
            )
        # poses near the route: a camera 1e6 m away from it renders nothing of the world
        checked_real("--lateral", self.lateral_m, 0.0, 5.0)
        checked_real("--heading-spread", self.heading_spread_deg, 0.0, 180.0)
        checked_real("commit_length", self.commit_length, 0.05, 2.0)
        CostParams.named(self.cost)


def random_valid_pose(
    world: World, sim: Simulator, rng: np.random.Generator, lateral: float, heading_spread: float
) -> tuple[np.ndarray, float]:
    """A pose near the route whose disc is clear of obstacles (bounded rejection sampling), and
    the route's arc length (m) it was drawn beside."""
    route = world.route
    for _ in range(POSE_TRIES):
        s = float(rng.uniform(0.0, route.length))
        h = route.heading_at(s)
        offset = float(rng.uniform(-lateral, lateral))
        p = route.point_at(s) + offset * np.array([-math.sin(h), math.cos(h)])
        pose = np.array([p[0], p[1], h + rng.uniform(-heading_spread, heading_spread)])
        sim.reset(pose)
        if sim.clearance() > MIN_CLEARANCE_M:
            return pose, s
    raise DatasetError(f"world {world.family}/{world.seed}: no valid pose in {POSE_TRIES} tries")


class Collector:
    """Renders and labels windows of frames (see module doc)."""

    def __init__(self, config: CollectConfig) -> None:
        self.config = config
        self.family = load_family(config.family)
        self.spec = CameraSpec(height=config.height, width=config.width)
        self.camera = Camera(self.spec)
        self.labeller = Labeller(
            Intrinsics.from_matrix(self.spec.intrinsics), CostParams.named(config.cost)
        )
        # a mixed family (by name or by file) draws corridor, office and clutter worlds
        self.families = (
            ["corridor", "office", "clutter"]
            if self.family.name == "mixed"
            else [self.family.name]
        )

    def shard(self, index: int, n_frames: int) -> dict[str, np.ndarray]:
        """The frames of shard ``index`` (``n_frames``, a multiple of the window)."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, index])
        seeds = self.family.splits[cfg.split]
        k = cfg.window
        n_windows = n_frames // k
        extra = ("goal", "action") + (("map",) if cfg.map else ())
        out: dict[str, list] = {f: [] for f in (*FIELDS, *extra)}
        world: World | None = None
        for w in range(n_windows):
            if w % WINDOWS_PER_WORLD == 0:
                world = generate_world(
                    self.family, int(seeds.start + rng.integers(len(seeds))), textured=cfg.textured
                )
                sim, scene = Simulator(world), Scene(world)
            assert world is not None
            poses, arcs, actions = self._window_poses(world, sim, rng)
            # Ids count in full shards, so a smaller last shard cannot reuse an earlier one's.
            window_id = index * (cfg.frames_per_shard // k) + w
            for step, (pose, arc) in enumerate(zip(poses, arcs, strict=True)):
                out["goal"].append(goal_vector(world.route, arc, pose))
                out["action"].append(actions[step] if step < len(actions) else NO_ACTION)
                frame = self.camera.render(scene, pose)
                if cfg.map:  # as the env computes it, from the exact (float64) pose
                    out["map"].append(egocentric_map(world, pose, cfg.height, cfg.width))
                out["rgb"].append(frame.rgb.copy())
                out["depth"].append(frame.depth.copy())
                out["normal"].append(frame.normal.copy())
                out["pose"].append(pose.astype(np.float32))
                out["world_seed"].append(world.seed)
                out["family"].append(self.families.index(world.family))
                out["window"].append(window_id)
                out["step"].append(step)
                safe, safe2 = primitive_safety(world, pose, DEFAULT_PRIMITIVES)
                out["safe"].append(safe)
                out["safe2m"].append(safe2)
        arrays = {
            f: np.stack(v)
            if f in ("rgb", "depth", "normal", "pose", "safe", "safe2m", "goal", "map")
            else np.asarray(v)
            for f, v in out.items()
            if f not in ("costs", "label")
        }
        labels = self.labeller(arrays["depth"])
        arrays["costs"] = labels.costs.astype(np.float32)
        arrays["label"] = labels.label.astype(np.int64)
        arrays["family"] = arrays["family"].astype(np.int16)
        for f in ("world_seed", "window", "step", "action"):
            arrays[f] = arrays[f].astype(np.int64)
        return arrays

    def _window_poses(
        self, world: World, sim: Simulator, rng: np.random.Generator
    ) -> tuple[list[np.ndarray], list[float], list[int]]:
        """K poses of one collision-free random walk, each one's arc length on the route
        (projected as the env does, near the previous one), and the K - 1 primitives flown
        between them."""
        cfg = self.config
        route = world.route
        for _ in range(WINDOW_TRIES):
            pose, s_drawn = random_valid_pose(
                world, sim, rng, cfg.lateral_m, math.radians(cfg.heading_spread_deg)
            )
            poses = [pose]
            arcs = [route.project(pose[:2], s_hint=s_drawn)[0]]
            actions: list[int] = []
            for _step in range(cfg.window - 1):
                actions.append(int(rng.integers(len(DEFAULT_PRIMITIVES))))
                flight = sim.fly(DEFAULT_PRIMITIVES, actions[-1], cfg.commit_length)
                if flight.collided or sim.clearance() <= MIN_CLEARANCE_M:
                    break
                poses.append(sim.pose)
                arcs.append(route.project(sim.pose[:2], s_hint=arcs[-1])[0])
            if len(poses) == cfg.window:
                return poses, arcs, actions
        raise DatasetError(
            f"world {world.family}/{world.seed}: no collision-free window of "
            f"{cfg.window} frames in {WINDOW_TRIES} tries"
        )


def _meta(config: CollectConfig, collector: Collector, n_shards: int) -> dict:
    k = collector.spec.intrinsics
    return {
        "format": FORMAT,
        "version": VERSION,
        "source": "rlnav",
        "collect": config.recorded(),
        "command": (
            f"rlnav data collect --family {config.family} --split {config.split} "
            f"--frames {config.frames} --seed {config.seed} --window {config.window}"
            + (" --map" if config.map else "")
        ),
        "families": collector.families,
        "intrinsics": {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]},
        "camera": asdict(collector.spec),
        "labeller": asdict(collector.labeller.params),
        "primitives": list(DEFAULT_PRIMITIVES.names),
        "safe_source": "world geometry",
        "robot_radius_m": ROBOT_RADIUS_M,
        "shards": n_shards,
        "frames": config.frames,
    }


def collect(
    config: CollectConfig, out: Path, resume: bool = False, console: Console | None = None
) -> Path:
    """Collect a dataset into ``out`` (see module doc); returns ``out``."""
    console = console or Console()
    out = Path(out)
    collector = Collector(config)
    per_shard = config.frames_per_shard - config.frames_per_shard % config.window
    total = math.ceil(config.frames / config.window) * config.window
    sizes = [per_shard] * (total // per_shard) + ([total % per_shard] if total % per_shard else [])
    meta = _meta(config, collector, len(sizes))
    done: set[int] = set()
    if (out / "meta.json").exists():
        if not resume:
            raise DatasetError(
                f"{out}: a dataset is already there; use --resume to continue it "
                "or choose another --out"
            )
        old = read_meta(out)
        if old.get("collect") != meta["collect"]:
            raise DatasetError(
                f"{out}/meta.json: key 'collect' differs from this command's "
                "settings; --resume needs the same settings"
            )
        remove_partial(out)
        done = set(complete_shards(out))
    elif out.is_dir():
        # a kill during the first meta.json write leaves only a writer's temporary files
        temporary = [p for p in out.iterdir() if is_temporary(p)]
        if len(temporary) != len(list(out.iterdir())):
            raise DatasetError(f"{out}: folder is not empty and holds no dataset")
        for p in temporary:
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    write_meta(out, meta)
    columns = (
        TextColumn("[bold]collect"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console) as progress:
        task = progress.add_task(
            "collect", total=total, rate="", completed=sum(sizes[i] for i in done if i < len(sizes))
        )
        for index, size in enumerate(sizes):
            if index in done:
                continue
            write_shard(out, index, collector.shard(index, size))
            progress.advance(task, size)
            speed = progress.tasks[0].speed
            progress.update(task, rate=f"{speed:,.0f} frames/s" if speed else "")
    console.print(f"wrote {total} frames in {len(sizes)} shards to {out}")
    return out
