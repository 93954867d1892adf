"""Benchmarks: rendered frames per second, env steps per second, and ViZDoom in the same run.

The README lists the targets; these functions only measure. Every figure is the median of
``repeats`` interleaved passes, so rlnav and its reference see the same machine drift.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from rlnav.agents.base import Policy
from rlnav.bench.render import (
    BENCH_FAMILIES,
    family_render_rate,
    in_fresh_process,
    large_building,
    paired_render_ratio,
    render_rate,
    timed_rate,
)
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.sim.env import NavEnv
from rlnav.world.config import load_family
from rlnav.world.families import generate_world

PAIRED_BUILDING_RATIO = "building / corridor worlds frame rate, 64x80 (paired passes)"
# building / corridor pairs: each repeat's from two fresh processes of eight pairs each
PAIRED_PROCESSES_PER_REPEAT = 2
PAIRS_PER_PROCESS = 8


@dataclass
class Measurement:
    """A named rate: median and range over passes."""

    name: str
    unit: str
    values: list[float]

    @property
    def median(self) -> float:
        return float(np.median(self.values))


def nested_median_interval(
    values: Sequence[float],
    group_size: int,
    confidence: float = 0.95,
    n_resamples: int = 9999,
    seed: int = 0,
) -> tuple[float, float]:
    """The ``confidence`` percentile interval of the median of ``values``, which come in
    consecutive groups of ``group_size`` (each group one process's): a two-stage bootstrap
    that draws the groups with replacement, then each drawn group's values with replacement,
    so that what differs between processes widens the interval as well as what differs within
    one. ``n_resamples`` replicates from ``seed``: (low, high)."""
    v = np.asarray(values, dtype=np.float64)
    if group_size < 1 or len(v) == 0 or len(v) % group_size:
        raise ValueError(f"{len(v)} values do not make groups of {group_size}")
    v = v.reshape(-1, group_size)
    n_groups = len(v)
    rng = np.random.default_rng(seed)
    groups = rng.integers(n_groups, size=(n_resamples, n_groups, 1))
    members = rng.integers(group_size, size=(n_resamples, n_groups, group_size))
    replicates = np.median(v[groups, members].reshape(n_resamples, -1), axis=1)
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(replicates, [alpha, 1.0 - alpha])
    return float(low), float(high)


def env_step_rate(seconds: float = 1.0, size: tuple[int, int] = (64, 80)) -> Callable[[], float]:
    """A pass of full env steps (physics + render + reward), resets included, in one process.

    The env cycles through a fixed pool of 8 worlds (generated before timing), random actions:
    the step's own cost. :func:`fresh_world_step_rate` is what training sees.
    """
    env = NavEnv("corridor", size=size)
    rng = np.random.default_rng(0)
    seeds = [int(s) for s in range(8)]
    for s in seeds:
        env._world(s)
    state = {"i": 0}
    env.reset(seed=0, options={"world_seed": seeds[0]})

    def batch() -> int:
        for _ in range(100):
            _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
            if term or trunc:
                state["i"] = (state["i"] + 1) % len(seeds)
                env.reset(options={"world_seed": seeds[state["i"]]})
        return 100

    return lambda: timed_rate(batch, seconds)


def fresh_world_step_rate(
    family: str, seconds: float = 1.0, size: tuple[int, int] = (64, 80)
) -> Callable[[], float]:
    """What training sees: random actions, and every reset in a world of the train split the
    env has not generated before (the split holds far more worlds than a pass can visit)."""
    env = NavEnv(family, size=size)
    rng = np.random.default_rng(1)
    env.reset(seed=0)

    def batch() -> int:
        for _ in range(50):
            _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
            if term or trunc:
                env.reset()
        return 50

    return lambda: timed_rate(batch, seconds)


def fresh_reset_ms(family: str, resets: int = 20) -> Callable[[], float]:
    """Median milliseconds of ``resets`` resets, each in a world not generated before."""
    env = NavEnv(family)
    env.reset(seed=0)
    state = {"seed": env.seeds.start + 500_000}

    def run() -> float:
        times = []
        for _ in range(resets):
            state["seed"] += 1
            t0 = time.perf_counter()
            env.reset(options={"world_seed": state["seed"]})
            times.append((time.perf_counter() - t0) * 1e3)
        return float(np.median(times))

    return run


def vizdoom_rate(seconds: float = 1.0) -> Callable[[], float] | None:
    """ViZDoom ``basic`` at 160x120, RGB + depth buffer, random actions; None if not installed."""
    try:
        import vizdoom as vzd  # optional: the "bench" extra
    except ImportError:
        return None
    import os
    import tempfile

    game = vzd.DoomGame()
    # ViZDoom writes its ini into the working directory unless told otherwise.
    game.set_doom_config_path(os.path.join(tempfile.mkdtemp(prefix="rlnav-vizdoom-"), "doom.ini"))
    game.load_config(os.path.join(vzd.scenarios_path, "basic.cfg"))
    game.set_screen_resolution(vzd.ScreenResolution.RES_160X120)
    game.set_screen_format(vzd.ScreenFormat.RGB24)
    game.set_depth_buffer_enabled(True)
    game.set_window_visible(False)
    game.set_sound_enabled(False)
    game.init()
    actions = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    rng = np.random.default_rng(0)

    def batch() -> int:
        for _ in range(100):
            if game.is_episode_finished():
                game.new_episode()
            state = game.get_state()
            _ = state.screen_buffer, state.depth_buffer
            game.make_action(actions[int(rng.integers(3))])
        return 100

    return lambda: timed_rate(batch, seconds)


def bench_env(repeats: int = 3, seconds: float = 1.0) -> list[Measurement]:
    """Interleaved passes of every env benchmark; returns one Measurement each."""
    passes: dict[str, tuple[str, Callable[[], float]]] = {
        "render 64x80 (rgb+depth+normal)": ("frames/s", render_rate(64, 80, seconds)),
        "render 120x160 (rgb+depth+normal)": ("frames/s", render_rate(120, 160, seconds)),
        "env step 64x80 (physics+render)": ("steps/s", env_step_rate(seconds, (64, 80))),
        "env step 120x160 (physics+render)": ("steps/s", env_step_rate(seconds, (120, 160))),
    }
    # the camera's cost against the world's size
    for name, family in (
        ("corridor worlds", "corridor"),
        ("building worlds", "building"),
        ("8x8-room building worlds", large_building()),
    ):
        rate, edges = family_render_rate(family, 64, 80, seconds)
        passes[f"render 64x80, {name} ({edges:.0f} edges)"] = ("frames/s", rate)
    for family in ("corridor", "office", "clutter", "mixed", "building"):
        passes[f"env step 64x80, fresh worlds, {family}"] = (
            "steps/s", fresh_world_step_rate(family, seconds)
        )
        passes[f"reset in a fresh world, {family}"] = ("ms (median)", fresh_reset_ms(family))
    doom = vizdoom_rate(seconds)
    if doom is not None:
        passes["vizdoom basic 160x120 (rgb+depth)"] = ("frames/s", doom)
    results = {name: Measurement(name, unit, []) for name, (unit, _) in passes.items()}
    # whether a large world's frame keeps a small one's rate: pairs of passes, in processes
    # of their own spread over the run (see nested_median_interval)
    paired = Measurement(PAIRED_BUILDING_RATIO, "ratio", [])
    with one_core():
        for _ in range(repeats):
            for name, (_, fn) in passes.items():
                results[name].values.append(fn())
            for _ in range(PAIRED_PROCESSES_PER_REPEAT):
                paired.values += in_fresh_process(
                    paired_render_ratio, "building", "corridor", PAIRS_PER_PROCESS, seconds / 8
                )
    results[PAIRED_BUILDING_RATIO] = paired
    return list(results.values())


@contextlib.contextmanager
def one_core() -> Iterator[None]:
    """Run the block on one CPU core (Linux affinity, where the OS offers it) with OpenCV's
    thread pool held to one thread: the env's figures are per core, as in a worker process."""
    threads = cv2.getNumThreads()
    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    cv2.setNumThreads(1)
    if affinity:
        os.sched_setaffinity(0, {min(affinity)})
    try:
        yield
    finally:
        cv2.setNumThreads(threads)
        if affinity:
            os.sched_setaffinity(0, affinity)


def label_rate(seconds: float = 1.0, batch: int = 64) -> Callable[[], float]:
    """A pass labelling batches of rendered 64x80 depth images (the default cost)."""
    from rlnav.data.labels import Intrinsics, Labeller

    spec = CameraSpec()
    cam = Camera(spec)
    labeller = Labeller(Intrinsics.from_matrix(spec.intrinsics))
    depths = []
    for family in BENCH_FAMILIES:
        world = generate_world(load_family(family), 0)
        scene = Scene(world)
        for s in np.linspace(0.0, world.route.length * 0.9, batch // len(BENCH_FAMILIES) + 1):
            p = world.route.point_at(s)
            pose = np.array([p[0], p[1], world.route.heading_at(float(s))])
            depths.append(cam.render(scene, pose).depth.copy())
    frames = np.stack(depths[:batch])

    def one() -> int:
        labeller(frames)
        return len(frames)

    return lambda: timed_rate(one, seconds)


def dataset_read_rate(root: str, seconds: float = 1.0, batch: int = 64) -> Callable[[], float]:
    """A pass reading random training batches (rgb, depth, normal, label) from a dataset."""
    from rlnav.data.format import FrameDataset

    ds = FrameDataset.open(root)
    rng = np.random.default_rng(0)
    fields = ("rgb", "depth", "normal", "label")

    def one() -> int:
        idx = np.sort(rng.choice(len(ds), size=min(batch, len(ds)), replace=False))
        shard = np.searchsorted(ds.offsets, idx, side="right") - 1
        for s in np.unique(shard):
            rows = idx[shard == s] - ds.offsets[s]
            for f in fields:
                np.asarray(ds.shards[s][f][rows])
        return len(idx)

    return lambda: timed_rate(one, seconds)


def bench_labels(repeats: int = 3, seconds: float = 1.0, frames: int = 1024) -> list[Measurement]:
    """Labels per second and dataset read throughput, interleaved passes."""
    import tempfile

    from rich.console import Console

    from rlnav.data.collect import CollectConfig, collect

    with tempfile.TemporaryDirectory(prefix="rlnav-bench-") as tmp:
        root = Path(tmp) / "ds"
        collect(CollectConfig("corridor", "train", frames, 0), root, console=Console(quiet=True))
        folder = _rgbd_folder(Path(tmp) / "tum", 16)
        passes = {
            "labels 64x80, batch 64 (authors cost)": ("labels/s", label_rate(seconds)),
            "import-rgbd 640x480 PNG pairs -> 64x80": (
                "frames/s",
                import_rate(folder, Path(tmp) / "imp", (64, 80), 64),
            ),
            "import-rgbd 640x480 PNG pairs -> 480x640": (
                "frames/s",
                import_rate(folder, Path(tmp) / "imp", (480, 640), 8),
            ),
            "dataset read, random batches of 64": (
                "frames/s",
                dataset_read_rate(str(root), seconds),
            ),
        }
        results = {name: Measurement(name, unit, []) for name, (unit, _) in passes.items()}
        for _ in range(repeats):
            for name, (_, fn) in passes.items():
                results[name].values.append(fn())
    return list(results.values())


def _rgbd_folder(root: Path, n: int) -> Path:
    """A TUM-style folder of ``n`` rendered 640x480 colour / 16-bit depth PNG pairs."""
    import cv2

    spec = CameraSpec(height=480, width=640, hfov_deg=2 * math.degrees(math.atan(320 / 518.86)))
    world = generate_world(load_family("office"), 0)
    cam, scene = Camera(spec), Scene(world)
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(n):
        s = world.route.length * (i + 0.5) / n
        p = world.route.point_at(s)
        f = cam.render(scene, np.array([p[0], p[1], world.route.heading_at(s)]))
        cv2.imwrite(str(root / "rgb" / f"{i:04d}.png"), f.rgb[..., ::-1])
        cv2.imwrite(
            str(root / "depth" / f"{i:04d}.png"), np.round(f.depth * 5000).astype(np.uint16)
        )
    return root


def import_rate(folder: Path, out: Path, size: tuple[int, int], frames: int) -> Callable[[], float]:
    """A pass: ``rlnav data import-rgbd folder`` of ``frames`` frames (cycling the folder's
    pairs), reading, labelling and writing included; frames/s."""
    import shutil

    from rich.console import Console

    from rlnav.data.labels import Intrinsics
    from rlnav.data.rgbd import import_rgbd, pair_by_name, read_rgbd_pairs

    files = pair_by_name(
        sorted((folder / "rgb").iterdir()), sorted((folder / "depth").iterdir()), folder
    )
    pairs = [files[i % len(files)] for i in range(frames)]
    k = Intrinsics(518.86, 518.86, 320.0, 240.0)

    def run() -> float:
        shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        import_rgbd(
            frames,
            read_rgbd_pairs(pairs, 5000.0),
            k,
            out,
            "bench",
            size=size,
            depth_scale=5000.0,
            console=Console(quiet=True),
        )
        return frames / (time.perf_counter() - t)

    return run


def _alexnet_reference() -> torch.nn.Module:
    """A reference network: an AlexNet-widths 5-conv classifier at 3x64x80."""
    from torch import nn

    def conv(a: int, b: int, k: int, s: int = 1) -> list[nn.Module]:
        return [nn.Conv2d(a, b, k, s, k // 2), nn.ReLU(True)]

    return nn.Sequential(
        *conv(3, 64, 11, 4),
        nn.MaxPool2d(2),
        *conv(64, 192, 5),
        nn.MaxPool2d(2),
        *conv(192, 384, 3),
        *conv(384, 256, 3),
        *conv(256, 256, 3),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
        nn.Linear(256, 5),
    )


def latency_ms(fn: Callable[[], object], batch: int, seconds: float) -> float:
    """Median milliseconds per frame of ``fn`` (one call = ``batch`` frames)."""
    for _ in range(3):
        fn()
    times: list[float] = []
    start = time.perf_counter()
    while time.perf_counter() - start < seconds or len(times) < 5:
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) / batch * 1e3


def bench_perception(
    repeats: int = 3, seconds: float = 1.0, threads: int = 2
) -> tuple[list[Measurement], dict[str, float]]:
    """Latency of the two-stage chain and the AlexNet reference at batch 1 and 64, and
    training throughput with the share of time spent waiting for data, with and without the
    reproducible mode's oneDNN and NNPACK switch (the same process: its MKL branch and ATen
    capability are the ones it started with), and in reproducible mode with MKL's own vector math
    (``RLNAV_PORTABLE_MATH=0``) to price ``rlnav.core.portable_math``."""
    import tempfile

    from rich.console import Console

    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.core.torch_setup import configure_torch
    from rlnav.perception.registry import PrimitiveClassifier, get_backbone

    configure_torch(threads)
    chain = PrimitiveClassifier(get_backbone("two-stage")()).eval()
    ref = _alexnet_reference().eval()
    passes: dict[str, tuple[str, Callable[[], float]]] = {}
    for batch in (1, 64):
        rgb = torch.rand(batch, 64, 80, 3)
        img = rgb.permute(0, 3, 1, 2).contiguous()

        def run_chain(x: torch.Tensor = rgb) -> object:
            with torch.inference_mode():
                return chain({"rgb": x})

        def run_ref(x: torch.Tensor = img) -> object:
            with torch.inference_mode():
                return ref(x)

        passes[f"two-stage chain, batch {batch}"] = (
            "ms/frame",
            functools.partial(latency_ms, run_chain, batch, seconds),
        )
        passes[f"AlexNet-widths reference, batch {batch}"] = (
            "ms/frame",
            functools.partial(latency_ms, run_ref, batch, seconds),
        )
    results = {name: Measurement(name, unit, []) for name, (unit, _) in passes.items()}
    for _ in range(repeats):
        for name, (_, fn) in passes.items():
            results[name].values.append(fn())
    training: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="rlnav-bench-") as tmp:
        for mode in ("fast", "reproducible", "reproducible, MKL vector math"):
            saved = os.environ.get("RLNAV_PORTABLE_MATH")
            os.environ["RLNAV_PORTABLE_MATH"] = "0" if mode.endswith("math") else "1"
            cfg = load_config(
                overrides={
                    "epochs": 2,
                    "stage1_epochs": 2,
                    "train_frames": 1024,
                    "val_frames": 128,
                    "train_data": f"{tmp}/train",
                    "val_data": f"{tmp}/val",
                    "threads": threads,
                    "reproducible": mode != "fast",
                }
            )
            try:
                run = train_supervised(
                    "two-stage", 0, Path(tmp) / mode.replace(", ", "-"), cfg,
                    console=Console(quiet=True),
                )
            finally:
                if saved is None:
                    del os.environ["RLNAV_PORTABLE_MATH"]
                else:
                    os.environ["RLNAV_PORTABLE_MATH"] = saved
            rows = list(csv.DictReader((run / "metrics.csv").open()))
            for phase in ("stage1", "stage2"):
                sel = [r for r in rows if r["phase"] == phase]
                training[f"{phase} training samples/s ({mode})"] = float(
                    np.median([float(r["samples_per_s"]) for r in sel])
                )
                training[f"{phase} data-wait share ({mode})"] = float(
                    np.mean([float(r["data_wait_share"]) for r in sel])
                )
        training.update(allocator_rates(Path(tmp), threads))
        for phase in ("stage1", "stage2"):
            training[f"{phase} reproducible-mode cost (fast / reproducible)"] = (
                training[f"{phase} training samples/s (fast)"]
                / training[f"{phase} training samples/s (reproducible)"]
            )
            training[f"{phase} portable-math cost (MKL's math / rlnav.core.portable_math)"] = (
                training[f"{phase} training samples/s (reproducible, MKL vector math)"]
                / training[f"{phase} training samples/s (reproducible)"]
            )
    return list(results.values()), training


def allocator_rates(
    tmp: Path, threads: int, frames: int = 1024, epochs: int = 2, attempts: int = 2
) -> dict[str, float]:
    """The same reproducible two-stage training as ``rlnav train`` runs it (``epochs`` per
    stage on ``frames`` of ``tmp/train``, validated on ``tmp/val``), in a child process each,
    with rlnav's kept freed memory and with glibc's default allocator
    (``RLNAV_KEEP_FREED_MEMORY=0``), alternated ``attempts`` times: each one's samples/s per
    phase, its CPU time over the attempts (the process's whole run: start, data, training,
    validation), the kernel's share of it and its minor page faults (pages the kernel zeroed
    and mapped: what keeping freed memory saves), and the ratios of the two ways. The rows'
    names say how many runs they sum ("two runs" at the bench's 2)."""
    import resource
    import subprocess
    import sys

    modes = {"kept freed memory": "1", "glibc's default allocator": "0"}
    sets = {
        "epochs": epochs, "stage1_epochs": epochs, "train_frames": frames, "val_frames": 128,
        "train_data": tmp / "train", "val_data": tmp / "val", "threads": threads,
    }
    rates: dict[str, list[float]] = {}
    cpu: dict[str, list[tuple[float, float]]] = {mode: [] for mode in modes}
    faults: dict[str, int] = dict.fromkeys(modes, 0)
    for attempt in range(attempts):
        for mode, keep in modes.items():
            out = tmp / f"allocator-{keep}-{attempt}"
            argv = [sys.executable, "-m", "rlnav.cli", "train", "--algo", "supervised"]
            argv += ["--backbone", "two-stage", "--out", str(out)]
            argv += [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(
                argv, env=os.environ | {"RLNAV_KEEP_FREED_MEMORY": keep},
                check=True, capture_output=True,
            )
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu[mode].append((after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime))
            faults[mode] += after.ru_minflt - before.ru_minflt
            rows = list(csv.DictReader((out / "metrics.csv").open()))
            for phase in ("stage1", "stage2"):
                rates.setdefault(f"{phase} training samples/s ({mode})", []).extend(
                    float(r["samples_per_s"]) for r in rows if r["phase"] == phase
                )
    out_: dict[str, float] = {k: float(np.median(v)) for k, v in rates.items()}
    runs = {1: "one run", 2: "two runs"}.get(attempts, f"{attempts} runs")
    for mode, times in cpu.items():
        user, kernel = (float(sum(t[i] for t in times)) for i in (0, 1))
        out_[f"training CPU s, {runs} ({mode})"] = user + kernel
        out_[f"training CPU share in the kernel ({mode})"] = kernel / (user + kernel)
        out_[f"training minor page faults, {runs} ({mode})"] = float(faults[mode])
    out_["training CPU time gain (glibc's default / kept)"] = (
        out_[f"training CPU s, {runs} (glibc's default allocator)"]
        / out_[f"training CPU s, {runs} (kept freed memory)"]
    )
    for phase in ("stage1", "stage2"):
        out_[f"{phase} kept-memory gain (kept / glibc's default)"] = (
            out_[f"{phase} training samples/s (kept freed memory)"]
            / out_[f"{phase} training samples/s (glibc's default allocator)"]
        )
    return out_


FUSION_BACKBONES = ("direct-rgb", "two-stage")
FUSION_ALGOS = ("supervised", "bc", "ppo")


def _fusion_policy(algo: str, backbone: str, fusion: str, frames: int) -> Policy:
    """A fresh closed-loop policy of ``algo`` at 64x80 reading rgb and goal (256 features),
    with ``fusion`` over ``frames`` frames, as a trained run of it would fly."""
    import gymnasium as gym

    if algo == "supervised":
        from rlnav.algos.supervised.model import build_model
        from rlnav.algos.supervised.policy import ClassifierPolicy

        model = build_model(backbone, 256, 64, 80, goal=True, fusion=fusion, frames=frames)
        return ClassifierPolicy(model, {"image_size": [64, 80]}, f"{backbone} {fusion}")
    if algo == "bc":
        from lerobot.configs.types import FeatureType, PolicyFeature

        from rlnav.algos.bc.policy import LeRobotPolicy
        from rlnav.lerobot_policy import RlnavBCConfig
        from rlnav.lerobot_policy.modeling_rlnav_bc import RlnavBCPolicy
        from rlnav.lerobot_policy.processor_rlnav_bc import make_rlnav_bc_pre_post_processors

        cfg = RlnavBCConfig(
            backbone=backbone,
            n_obs_steps=frames,
            fusion=fusion,
            device="cpu",
            push_to_hub=False,
            input_features={
                "observation.images.rgb": PolicyFeature(FeatureType.VISUAL, (3, 64, 80)),
                "observation.goal": PolicyFeature(FeatureType.STATE, (2,)),
            },
            output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
        )
        pre, _ = make_rlnav_bc_pre_post_processors(cfg)
        return LeRobotPolicy(RlnavBCPolicy(cfg), pre, f"bc {backbone}")
    from rlnav.algos.ppo.model import policy_class, policy_kwargs, sb3_space, windowed
    from rlnav.algos.ppo.policy import SB3Policy
    from rlnav.data.window import frame_history
    env = NavEnv("corridor", obs_keys=["rgb"], goal=True, size=(64, 80))
    window = frames if windowed(fusion, frames) else 1
    space = frame_history(env, window).observation_space if window > 1 else None
    space = space or sb3_space(env.observation_space)  # type: ignore[arg-type]
    recurrent = fusion == "lstm"  # PPO's RecurrentPPO, one frame a step
    fusion = "none" if recurrent else fusion
    kwargs = policy_kwargs(
        {"net_arch": {"pi": [64], "vf": [64]}}, backbone, 256, fusion, frames, recurrent
    )
    net = policy_class(fusion, window, recurrent)(
        space, gym.spaces.Discrete(5), lambda _: 0.0, **kwargs
    )
    net.set_training_mode(False)
    return SB3Policy(net, ("rgb", "goal"), None, (64, 80), frames=window, recurrent=recurrent)


def bench_fusion(
    repeats: int = 3,
    seconds: float = 1.0,
    threads: int = 1,
    frames: int = 4,
    algos: tuple[str, ...] = FUSION_ALGOS,
) -> list[Measurement]:
    """Closed-loop decision latency (ms) per algo, backbone and fusion: the single-frame
    policy, and each fusion over windows of ``frames`` frames, as the algo's policy class flies
    a run (a new 64x80 observation and goal per decision, the backbone once per frame, the
    window of features kept). PPO has one more row, ``lstm``: RecurrentPPO, one frame a
    step."""
    from rlnav.core.torch_setup import configure_torch
    from rlnav.perception.fusion import FUSIONS

    configure_torch(threads)
    rng = np.random.default_rng(0)
    observations = [
        {"rgb": rng.integers(0, 256, (64, 80, 3), np.uint8), "goal": rng.random(2, np.float32)}
        for _ in range(32)
    ]
    passes: dict[str, Callable[[], float]] = {}
    for algo in algos:
        for backbone in FUSION_BACKBONES:
            variants = [("none", 1)] + [(f, frames) for f in FUSIONS]
            if algo == "ppo":  # PPO's recurrent policy over the episode has its own name
                variants.append(("lstm", 1))
            for fusion, k in variants:
                torch.manual_seed(0)
                policy = _fusion_policy(algo, backbone, fusion, k)
                policy.reset(0)
                state = {"i": 0}

                def decide(p: Policy = policy, st: dict = state) -> object:
                    st["i"] = (st["i"] + 1) % len(observations)
                    return p.act(observations[st["i"]], {})

                name = f"{algo} {backbone}, {fusion}, {k} frame{'s' if k > 1 else ''}"
                if fusion == "lstm":
                    name = f"{algo} {backbone}, lstm, recurrent"
                passes[name] = functools.partial(latency_ms, decide, 1, seconds)
    results = {name: Measurement(name, "ms/decision", []) for name in passes}
    for _ in range(repeats):
        for name, fn in passes.items():
            results[name].values.append(fn())
    return list(results.values())
