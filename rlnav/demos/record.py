"""Demonstrations as LeRobot datasets (v3 layout, a local root, never pushed).

``record_demos`` flies the privileged expert in a family's worlds and stores every decision as a
LeRobot frame; ``fly_labelled`` is the same loop with another policy flying and the expert only
labelling (DAgger); ``append_episodes`` adds such episodes to a dataset. Features::

    observation.images.rgb  (H, W, 3) image   the camera (PNG in the parquet files)
    observation.depth       (H, W, 1) float32 metres, when asked
    observation.normal      (H, W, 3) float32 unit normals, when asked
    observation.map         (H, W, 1) float32 clearance around the robot, m (privileged), when
                            asked
    observation.goal        (2,) float32      distance (m) and bearing (rad) of the route 2 m ahead
    action                  (1,) int64        the expert's primitive for this observation
    flown_action            (1,) int64        the primitive flown (= action for expert demos)
    next.reward, next.done, next.success      the step's reward, episode end and success
    pose                    (3,) float32      x, y (m), heading (rad) at the observation
    world_seed, start_seed  (1,) int64        the episode's world and start (replayable)

plus LeRobot's own ``timestamp``, ``frame_index``, ``episode_index``, ``index`` and ``task``
(``route`` or ``roam``'s prompt). The rate is one decision per primitive step (2 per second).

An interrupted recording resumes: episodes are recorded in chunks, each a finished LeRobot
dataset under ``OUT.partial/`` marked done once complete; a rerun skips finished chunks, records
the rest and merges them with LeRobot's ``aggregate_datasets`` before renaming into ``OUT``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import rlnav.lerobot_policy  # noqa: F401  (offline, quiet LeRobot)
from rlnav.agents.base import PRIVILEGED_KEY, Policy
from rlnav.core.files import atomic_write, read_json, temporary_beside
from rlnav.data.format import DatasetError
from rlnav.demos.content import record_content
from rlnav.demos.schema import CARRIER_KEY, carried_spec, store_family
from rlnav.sim.env import NavEnv
from rlnav.sim.physics import SPEED_M_S

REPO_ID = "rlnav/demos"
SPEC_FILE = "rlnav_demos.json"  # in meta/: how the dataset was made
CHUNK_EPISODES = 50
IMAGE_NAMES = ["height", "width", "channels"]
TASK_PROMPTS = {"route": "fly to the end of the route", "roam": "fly without a collision"}
DEMO_IMAGES = ("rgb", "depth", "normal", "map")  # map: rlnav.sim.clearance, privileged


@dataclass(frozen=True)
class DemoSpec:
    """Which demonstrations: family, episodes, first seed, task, split, images, size.

    Episode ``i`` flies world ``first + (block(seed) + i) mod n_worlds`` of the split from
    start seed ``1000 * seed + i`` (``offset`` shifts ``i``: DAgger rounds fly other
    episodes). Seed 0's block starts at 0; another seed's at a place drawn from it
    (:func:`world_block`), so two seeds share a world only by chance, not 199 of 200 as when
    seed ``S`` started at world ``S``.
    """

    family: str = "corridor"
    episodes: int = 200
    seed: int = 0
    task: str = "route"
    split: str = "train"
    images: tuple[str, ...] = ("rgb",)
    size: tuple[int, int] = (64, 80)
    offset: int = 0
    expert: str = "privileged"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise DatasetError(f"--episodes {self.episodes}: expected at least 1")
        if self.seed < 0:
            raise DatasetError(f"--seed {self.seed}: expected a seed >= 0")
        bad = [k for k in self.images if k not in DEMO_IMAGES]
        if bad or "rgb" not in self.images:
            raise DatasetError(
                f"--images {','.join(self.images)}: expected rgb and optionally depth, normal, "
                "map"
            )
        if self.task not in TASK_PROMPTS:
            raise DatasetError(f"--task {self.task}: expected route or roam")
        if self.expert != "privileged":
            raise DatasetError(f"--expert {self.expert}: the only expert is 'privileged'")

    def episode_seeds(self, env: NavEnv, i: int) -> tuple[int, int]:
        """(world seed, start seed) of episode ``i``."""
        first, n = env.seeds.start, len(env.seeds)
        j = self.offset + i
        return first + (world_block(self.seed, n) + j) % n, 1000 * self.seed + j

    def to_json(self) -> dict[str, Any]:
        """The spec as JSON types (lists for tuples)."""
        out = asdict(self)
        out["images"], out["size"] = list(self.images), list(self.size)
        return out


def world_block(seed: int, n_worlds: int) -> int:
    """Where the worlds of demo seed ``seed`` start among a split's ``n_worlds``: 0 for seed 0
    (the committed demos'), else a place drawn from the seed (NumPy's PCG64, not CPU-bound)."""
    if seed == 0:
        return 0
    return int(np.random.default_rng([20261222, seed]).integers(n_worlds))


def demo_env(spec: DemoSpec) -> NavEnv:
    """The env demonstrations are recorded in (the spec's images and the goal)."""
    return NavEnv(
        family=spec.family,
        split=spec.split,
        task=spec.task,
        size=tuple(spec.size),
        obs_keys=list(spec.images),
        goal=True,
    )


def fps(env: NavEnv) -> int:
    """Decisions per second of simulated time (one primitive step each)."""
    return max(1, round(SPEED_M_S / env.commit_length))


def features(spec: DemoSpec) -> dict[str, dict[str, Any]]:
    """The LeRobot feature spec of a demo dataset; the ``action`` feature's ``info`` carries
    the spec (:func:`rlnav.demos.schema.carried_spec`) so that LeRobot's tools keep it."""
    h, w = spec.size
    out: dict[str, dict[str, Any]] = {
        "observation.images.rgb": {"dtype": "image", "shape": (h, w, 3), "names": IMAGE_NAMES}
    }
    if "depth" in spec.images:
        out["observation.depth"] = {"dtype": "float32", "shape": (h, w, 1), "names": IMAGE_NAMES}
    if "normal" in spec.images:
        out["observation.normal"] = {"dtype": "float32", "shape": (h, w, 3), "names": IMAGE_NAMES}
    if "map" in spec.images:
        out["observation.map"] = {"dtype": "float32", "shape": (h, w, 1), "names": IMAGE_NAMES}
    scalar = {"shape": (1,), "names": None}
    out |= {
        "observation.goal": {
            "dtype": "float32",
            "shape": (2,),
            "names": ["distance_m", "bearing_rad"],
        },
        "action": {
            "dtype": "int64",
            "shape": (1,),
            "names": ["primitive"],
            "info": {CARRIER_KEY: carried_spec(spec)},
        },
        "flown_action": {"dtype": "int64", **scalar},
        "next.reward": {"dtype": "float32", **scalar},
        "next.done": {"dtype": "bool", **scalar},
        "next.success": {"dtype": "bool", **scalar},
        "pose": {"dtype": "float32", "shape": (3,), "names": ["x_m", "y_m", "heading_rad"]},
        "world_seed": {"dtype": "int64", **scalar},
        "start_seed": {"dtype": "int64", **scalar},
    }
    return out


def fly_labelled(
    env: NavEnv,
    labeller: Policy,
    world_seed: int,
    start_seed: int,
    actor: Policy | None = None,
) -> list[dict[str, Any]]:
    """One episode as LeRobot frames: ``actor`` flies (default: the labeller itself), the
    privileged ``labeller`` gives every visited observation its ``action``."""
    obs, info = env.reset(seed=start_seed, options={"world_seed": world_seed})
    labeller.reset(start_seed)
    if actor is not None:
        actor.reset(start_seed)
    frames = []
    task = TASK_PROMPTS[env.task]
    while True:
        pose = np.asarray(env.pose, np.float32).copy()
        label = labeller.act(obs, {**info, PRIVILEGED_KEY: env.privileged_view()})
        flown = label if actor is None else actor.act(obs, info)
        frame: dict[str, Any] = {"observation.images.rgb": np.asarray(obs["rgb"]).copy()}
        if "depth" in obs:
            frame["observation.depth"] = np.asarray(obs["depth"], np.float32).reshape(
                *obs["depth"].shape[:2], 1
            )
        if "normal" in obs:
            frame["observation.normal"] = np.asarray(obs["normal"], np.float32).copy()
        if "map" in obs:
            frame["observation.map"] = np.asarray(obs["map"], np.float32).copy()
        frame["observation.goal"] = np.asarray(obs["goal"], np.float32).copy()
        obs, reward, terminated, truncated, info = env.step(flown)
        done = bool(terminated or truncated)
        frame |= {
            "action": np.array([label], np.int64),
            "flown_action": np.array([flown], np.int64),
            "next.reward": np.array([reward], np.float32),
            "next.done": np.array([done]),
            "next.success": np.array([bool(info["is_success"]) and done]),
            "pose": pose,
            "world_seed": np.array([world_seed], np.int64),
            "start_seed": np.array([start_seed], np.int64),
            "task": task,
        }
        frames.append(frame)
        if done:
            return frames


def _record_chunk(
    spec: DemoSpec, root: Path, episodes: range, on_episode: Callable[[int], None]
) -> None:
    """Record ``episodes`` of ``spec`` with the expert into a new LeRobot dataset at ``root``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rlnav.agents.expert import Expert

    env, expert = demo_env(spec), Expert()
    ds = LeRobotDataset.create(
        REPO_ID, fps=fps(env), features=features(spec), root=root, use_videos=False
    )
    try:
        for i in episodes:
            world_seed, start_seed = spec.episode_seeds(env, i)
            frames = fly_labelled(env, expert, world_seed, start_seed)
            for frame in frames:
                ds.add_frame(frame)
            ds.save_episode()
            on_episode(len(frames))
    finally:
        ds.finalize()
        env.close()


def _merge(parts: Sequence[Path], out: Path) -> None:
    """One LeRobot dataset at ``out`` from finished datasets ``parts`` (LeRobot's aggregate).

    Each part's data file is kept as its own file (``concatenate_data=False``): packing them
    into one file rereads and rewrites the growing file for every part, which made merging
    2,000 demo episodes (40 parts, ~115 MB) run over 25 minutes; kept apart they merged in
    96 s. The frames' global indices, the stats (aggregated from the parts' either way) and
    what a loader reads are the same.
    """
    if len(parts) == 1:
        shutil.copytree(parts[0], out)
        return
    from lerobot.datasets.aggregate import aggregate_datasets

    aggregate_datasets(
        repo_ids=[REPO_ID] * len(parts),
        aggr_repo_id=REPO_ID,
        roots=list(parts),
        aggr_root=out,
        concatenate_data=False,
    )


def record_demos(spec: DemoSpec, out: Path, console: Any = None) -> Path:
    """Record ``spec.episodes`` expert episodes as a LeRobot dataset at ``out`` (see module
    doc); a rerun after an interruption resumes, a finished dataset of the same spec is kept."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    console = console or Console()
    out = Path(out)
    wanted = spec.to_json()
    if out.exists():
        if read_spec(out) == wanted:
            console.print(f"{out}: these demonstrations are already recorded")
            return out
        raise DatasetError(f"{out}: already exists and holds other data; choose another --out")
    staging = out.with_name(out.name + ".partial")
    staging.mkdir(parents=True, exist_ok=True)
    spec_path = staging / SPEC_FILE
    if spec_path.is_file() and read_json(spec_path, DatasetError) != wanted:
        raise DatasetError(
            f"{spec_path}: an interrupted recording with other settings; remove {staging} "
            "or record with the same settings to resume it"
        )
    atomic_write(spec_path, json.dumps(wanted, indent=2).encode())
    starts = list(range(0, spec.episodes, CHUNK_EPISODES))
    done = [k for k in range(len(starts)) if (staging / f"chunk-{k:03d}.done").is_file()]
    columns = (
        TextColumn("[bold]demos"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("episodes {task.fields[rate]}"),
        TimeRemainingColumn(),
    )
    frames = sum(_chunk_frames(staging / f"chunk-{k:03d}.done") for k in done)
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("demos", total=spec.episodes, rate="")
        progress.update(
            task, completed=sum(min(CHUNK_EPISODES, spec.episodes - starts[k]) for k in done)
        )
        counted = [0]

        def on_episode(n: int) -> None:
            counted[0] += n
            progress.advance(task)
            speed = progress.tasks[0].speed
            progress.update(task, rate=f"{speed * 60:,.0f}/min" if speed else "")

        for k, start in enumerate(starts):
            if k in done:
                continue
            root = staging / f"chunk-{k:03d}"
            shutil.rmtree(root, ignore_errors=True)
            _record_chunk(
                spec, root, range(start, min(start + CHUNK_EPISODES, spec.episodes)), on_episode
            )
            atomic_write(
                staging / f"chunk-{k:03d}.done", json.dumps({"frames": counted[0]}).encode()
            )
            frames += counted[0]
            counted[0] = 0
    merged = staging / "merged"
    shutil.rmtree(merged, ignore_errors=True)
    _merge([staging / f"chunk-{k:03d}" for k in range(len(starts))], merged)
    atomic_write(merged / "meta" / SPEC_FILE, json.dumps(wanted, indent=2).encode())
    store_family(spec.family, merged / "meta")
    content = record_content(merged)  # last: it hashes every other file
    merged.rename(out)
    shutil.rmtree(staging)
    console.print(f"wrote {spec.episodes} episodes ({frames} frames) to {out}")
    console.print(f"content sha256 {content} (every file, byte for byte; meta/rlnav_content.json)")
    return out


def _chunk_frames(marker: Path) -> int:
    """The frame count an interrupted recording's chunk marker holds, checked."""
    from rlnav.core.json_values import is_whole

    value = read_json(marker, DatasetError)
    frames = value.get("frames") if isinstance(value, dict) else None
    if not is_whole(frames, 0, 10**12) or set(value) != {"frames"}:
        raise DatasetError(
            f"{marker}: expected {{\"frames\": N}} with N a whole number >= 0, got "
            f"{str(value)[:80]}; remove {marker.parent} to record afresh"
        )
    return int(value["frames"])


def read_spec(root: Path) -> dict[str, Any] | None:
    """The :class:`DemoSpec` (as JSON) a dataset was recorded with, checked
    (:func:`rlnav.demos.schema.check_spec`), or None when the dataset has none."""
    from rlnav.demos.schema import check_spec

    path = Path(root) / "meta" / SPEC_FILE
    if not path.exists():
        return None
    out = read_json(path, DatasetError)
    check_spec(path, out)
    return out


def open_demos(root: Path, **kwargs: Any) -> Any:
    """LeRobot's ``LeRobotDataset`` for a local demo root, checked first
    (:func:`rlnav.demos.schema.check_demos`): a missing, incomplete, corrupt or inconsistent
    dataset is a one-line :class:`DatasetError` naming the file."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rlnav.demos.schema import check_demos

    root = Path(root)
    info = root / "meta" / "info.json"
    if not info.is_file():
        hint = (
            " (an interrupted recording? rerun the same command)"
            if root.with_name(root.name + ".partial").exists()
            else ""
        )
        raise DatasetError(f"{info}: no such file; {root} is not a LeRobot dataset{hint}")
    check_demos(root)
    try:
        ds = LeRobotDataset(REPO_ID, root=root, video_backend="pyav", **kwargs)
        expected = ds.meta.total_frames
        if len(ds) != expected:
            raise DatasetError(f"{root}/data: {len(ds)} frames, meta/info.json says {expected}")
        for key in ("action", "observation.images.rgb"):
            if key not in ds.features:
                raise DatasetError(f"{info}: feature {key!r} missing; not an rlnav demo dataset")
    except DatasetError:
        raise
    except Exception as exc:  # pyarrow, json and LeRobot's own checks raise many kinds
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"{root}: not a readable LeRobot dataset ({first})") from None
    return ds


def write_episodes(
    root: Path, frames_by_episode: Sequence[list[dict[str, Any]]], spec: DemoSpec
) -> Path:
    """Episodes (lists of frames from :func:`fly_labelled`) as a new LeRobot dataset at
    ``root``, written beside it and renamed into place once finished."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    tmp = temporary_beside(root)
    shutil.rmtree(tmp, ignore_errors=True)
    env = demo_env(spec)
    ds = LeRobotDataset.create(
        REPO_ID, fps=fps(env), features=features(spec), root=tmp, use_videos=False
    )
    env.close()
    try:
        for frames in frames_by_episode:
            for frame in frames:
                ds.add_frame(dict(frame))
            ds.save_episode()
    finally:
        ds.finalize()
    atomic_write(tmp / "meta" / SPEC_FILE, json.dumps(spec.to_json(), indent=2).encode())
    store_family(spec.family, tmp / "meta")
    record_content(tmp)
    tmp.rename(root)
    return root


def merge_datasets(parts: Sequence[Path], out: Path, spec: DemoSpec | None = None) -> Path:
    """One LeRobot dataset at ``out`` holding the episodes of ``parts`` in order (LeRobot's
    ``aggregate_datasets``), renamed into place once complete; ``spec`` is recorded with it."""
    out = Path(out)
    tmp = temporary_beside(out)
    shutil.rmtree(tmp, ignore_errors=True)
    _merge([Path(p) for p in parts], tmp)
    if spec is not None:
        atomic_write(tmp / "meta" / SPEC_FILE, json.dumps(spec.to_json(), indent=2).encode())
        store_family(spec.family, tmp / "meta")
    record_content(tmp)  # a part's own content file, copied with it, is replaced
    tmp.rename(out)
    return out
