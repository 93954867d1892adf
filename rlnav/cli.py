"""The ``rlnav`` command.

    rlnav compare                          the main job: gallery + closed-loop comparison
    rlnav env list                         registered envs and their families
    rlnav env show FAMILY --seed N --out FILE.png
    rlnav bench env                        frames/s and steps/s (ViZDoom beside, if installed)
    rlnav bench labels                     labels/s and dataset read frames/s
    rlnav bench learn                      PPO env steps/s per backbone, zero-cost env beside
    rlnav train --algo supervised|ppo|bc --backbone NAME [--set KEY=VALUE] [--resume]
    rlnav eval RUN|random|straight|route-follower|expert --task route|roam --episodes N
    rlnav data collect --family F --split S --frames N --seed S --out DIR
    rlnav data demos --family F --episodes N --seed S --out DIR
    rlnav data stats DATASET
    rlnav data verify DATASET
    rlnav select-checkpoint LEROBOT_OUTPUT_DIR   rlnav's BC model selection for lerobot-train
    rlnav data import-rgbd nyu FILE.mat --out DIR | folder DIR --fx .. --out DIR
    rlnav doctor                           does this machine reproduce the committed numbers?

User errors (bad names, files, keys, values) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import signal
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rlnav.algos.registry import known_algos
from rlnav.world.config import ConfigError, load_family

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
FAST_HELP = (
    "skip the reproducible mode: about 2x faster training, but the weights then depend on the CPU "
    "(see docs/reproducibility.md)"
)


class _DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows each option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default in (None, False, argparse.SUPPRESS):
            return action.help
        return super()._get_help_string(action)


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} must look like HxW, e.g. 64x80") from None
    if h < 1 or w < 1:
        raise argparse.ArgumentTypeError(f"size {text!r} must be positive")
    return h, w


def _cmd_doctor(args: argparse.Namespace, console: Console) -> int:
    from rlnav.repro import goldens
    from rlnav.repro.doctor import run_doctor

    layers = goldens.LAYERS
    if args.layers:
        layers = tuple(x.strip() for x in args.layers.split(",") if x.strip())
        unknown = sorted(set(layers) - set(goldens.LAYERS))
        if unknown:
            raise ConfigError(
                f"--layers: unknown layer(s) {', '.join(unknown)}; known: "
                + ", ".join(goldens.LAYERS)
            )
    against = Path(args.against) if args.against else goldens.GOLDENS_FILE
    try:
        reference = goldens.read_goldens(against)
    except ValueError as exc:
        raise ConfigError(f"--against {exc}") from None
    return run_doctor(console, layers, Path(args.json) if args.json else None, reference)


def _cmd_env_list(args: argparse.Namespace, console: Console) -> int:
    from rlnav import ENV_IDS
    from rlnav.world.config import load_family

    table = Table(title="rlnav envs")
    for col in ("id", "family", "file", "train", "val", "test"):
        table.add_column(col)
    for family, env_id in ENV_IDS.items():
        c = load_family(family)
        table.add_row(
            env_id,
            family,
            c.source.name,
            *(f"[{c.splits[s].start}, {c.splits[s].stop})" for s in ("train", "val", "test")),
        )
    console.print(table)
    return 0


def _cmd_env_show(args: argparse.Namespace, console: Console) -> int:
    from rlnav.sim.camera import CameraSpec
    from rlnav.sim.env import MAX_IMAGE_PX, MAX_MOVING
    from rlnav.sim.viz import save_png, world_sheet
    from rlnav.world.config import checked_whole, load_family
    from rlnav.world.families import generate_world

    # the env's own bounds: what this shows is what NavEnv accepts
    for v in args.size:
        checked_whole("--size", v, 8, MAX_IMAGE_PX)
    checked_whole("--moving-obstacles", args.moving_obstacles, 0, MAX_MOVING)
    config = load_family(args.family)
    seeds = config.splits[args.split]
    seed = seeds.start if args.seed is None else args.seed
    if seed not in seeds:
        raise ConfigError(
            f"--seed {seed} is outside the {args.split} split of {config.name} "
            f"[{seeds.start}, {seeds.stop})"
        )
    world = generate_world(
        config, seed, textured=not args.textureless, moving_obstacles=args.moving_obstacles
    )
    spec = CameraSpec(height=args.size[0], width=args.size[1])
    path = save_png(
        args.out, world_sheet(world, spec=spec, title=f"{config.name} {args.split} seed {seed}")
    )
    console.print(
        f"wrote {path} (route {world.route.length:.1f} m, {len(world.obstacles)} obstacles)"
    )
    return 0


def _print_measurements(title: str, results: dict, console: Console, fmt: str = ",.0f") -> None:
    table = Table(title=title)
    for col in ("benchmark", "median", "range", "unit"):
        table.add_column(col)
    for m in results.values():
        f = ",.1f" if m.unit.startswith("ms") else fmt  # milliseconds need their decimal
        table.add_row(m.name, f"{m.median:{f}}", f"{min(m.values):{f}}-{max(m.values):{f}}", m.unit)
    console.print(table)


def _cmd_bench_env(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import bench_env

    console.print(
        f"measuring: {args.repeats} interleaved passes of {args.seconds:g} s each, one process "
        "on one core"
    )
    results = {m.name: m for m in bench_env(args.repeats, args.seconds)}
    _print_measurements("rlnav bench env (median of passes)", results, console)
    doom = results.get("vizdoom basic 160x120 (rgb+depth)")
    ratio = None
    if doom is None:
        console.print("ViZDoom not installed (uv sync --extra bench): no same-run ratio")
    else:
        ratio = results["render 120x160 (rgb+depth+normal)"].median / doom.median
        console.print(
            f"ratio rlnav 120x160 render / ViZDoom 160x120 rgb+depth: {ratio:.2f} (target >= 1.0)"
        )
    if args.out:
        _write_bench(
            Path(args.out),
            f"rlnav bench env --repeats {args.repeats} --seconds {args.seconds:g} --out {args.out}",
            results,
            {"ratio_render_120x160_vs_vizdoom": ratio},
        )
        console.print(f"wrote {args.out}")
    return 0


def _cmd_bench_learn(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.learn import bench_learn
    from rlnav.bench.stages import Measurement

    console.print(
        f"measuring PPO: {args.updates} updates of 1,024 steps per configuration after a "
        "warm-up (4 subprocess envs, 1 torch thread)"
    )
    rates = bench_learn(args.updates, console)
    results = {k: Measurement(k, "env steps/s", [v]) for k, v in rates.items()}
    _print_measurements("rlnav bench learn", results, console)
    ratios = {
        "frozen_two_stage_vs_nature_cnn": rates["two-stage frozen on rlnav env"]
        / rates["nature-cnn scratch on rlnav env"],
        "nature_cnn_rlnav_env_vs_zero_cost_env": rates["nature-cnn scratch on rlnav env"]
        / rates["nature-cnn scratch on zero-cost env"],
        "frozen_two_stage_rlnav_env_vs_zero_cost_env": rates["two-stage frozen on rlnav env"]
        / rates["two-stage frozen on zero-cost env"],
    }
    console.print(
        f"frozen two-stage / nature-cnn: {ratios['frozen_two_stage_vs_nature_cnn']:.2f} "
        "(target >= 0.5, aim 1.0)"
    )
    for key in (
        "nature_cnn_rlnav_env_vs_zero_cost_env",
        "frozen_two_stage_rlnav_env_vs_zero_cost_env",
    ):
        console.print(
            f"{key.replace('_', ' ')}: {ratios[key]:.2f} (target >= 0.8: the env costs <= 20%)"
        )
    if args.out:
        _write_bench(
            Path(args.out),
            f"rlnav bench learn --updates {args.updates} --out {args.out}",
            results,
            ratios,
        )
        console.print(f"wrote {args.out}")
    return 0


def _cmd_bench_bc(args: argparse.Namespace, console: Console) -> int:
    import tempfile

    from rlnav.bench.bc import bench_bc
    from rlnav.bench.stages import Measurement
    from rlnav.core.torch_setup import torch_settings
    from rlnav.demos.record import DemoSpec, record_demos

    with tempfile.TemporaryDirectory() as tmp:
        demos = Path(args.demos) if args.demos else Path(tmp) / "demos"
        if not args.demos:
            record_demos(DemoSpec("corridor", episodes=30, seed=0), demos, console=console)
        console.print(
            f"measuring BC: {args.steps} steps of batch {args.batch_size} per configuration, "
            "2 torch threads, after 10 warm-up steps"
        )
        with torch_settings(2, deterministic=True, reproducible=False):
            rates = bench_bc(demos, args.steps, args.batch_size, console)

    def unit(key: str) -> str:
        return "share" if "share" in key else "s" if key.endswith(" s") else "samples/s"

    results = {
        f"{config}: {k}": Measurement(f"{config}: {k}", unit(k), [v])
        for config, row in rates.items()
        for k, v in row.items()
    }
    _print_measurements("rlnav bench bc", results, console, fmt=",.2f")
    ratios = {
        f"{config}: rlnav / lerobot samples/s": row["rlnav samples/s"] / row["lerobot samples/s"]
        for config, row in rates.items()
    }
    for k, v in ratios.items():
        console.print(f"{k}: {v:.2f}")
    if args.out:
        _write_bench(
            Path(args.out),
            f"rlnav bench bc --steps {args.steps} --batch-size {args.batch_size} --out {args.out}",
            results,
            ratios,
        )
        console.print(f"wrote {args.out}")
    return 0


def _cmd_bench_labels(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import bench_labels

    console.print(
        f"measuring: {args.repeats} interleaved passes of {args.seconds:g} s each, "
        "one process (a 1,024-frame dataset is collected first)"
    )
    results = {m.name: m for m in bench_labels(args.repeats, args.seconds)}
    _print_measurements("rlnav bench labels (median of passes)", results, console)
    rate = results["labels 64x80, batch 64 (authors cost)"].median
    console.print(f"labels/s vs target 1,000: ratio {rate / 1000:.2f}")
    for size, target in (("64x80", 100), ("480x640", 10)):
        got = results[f"import-rgbd 640x480 PNG pairs -> {size}"].median
        console.print(f"import-rgbd to {size}: {got:,.1f} frames/s vs target {target}")
    if args.out:
        _write_bench(
            Path(args.out),
            f"rlnav bench labels --repeats {args.repeats} --seconds "
            f"{args.seconds:g} --out {args.out}",
            results,
            {},
        )
        console.print(f"wrote {args.out}")
    return 0


def _cmd_bench_perception(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import bench_perception

    console.print(
        f"measuring: {args.repeats} interleaved passes, torch on {args.threads} "
        "threads, then a short two-stage training run"
    )
    measured, training = bench_perception(args.repeats, args.seconds, args.threads)
    results = {m.name: m for m in measured}
    _print_measurements("rlnav bench perception (median of passes)", results, console, ".2f")
    for batch, target in ((1, 10.0), (64, 2.0)):
        chain = results[f"two-stage chain, batch {batch}"].median
        ref = results[f"AlexNet-widths reference, batch {batch}"].median
        console.print(
            f"batch {batch}: chain {chain:.2f} ms/frame (target < {target:g}), "
            f"{chain / ref:.2f}x the AlexNet-widths reference"
        )
    for k, v in training.items():
        text = f"{v:.1%}" if "share" in k else (f"{v:.2f}x" if "cost" in k else f"{v:,.0f}")
        console.print(f"{k}: {text}")
    if args.out:
        _write_bench(
            Path(args.out),
            f"rlnav bench perception --repeats {args.repeats} "
            f"--seconds {args.seconds:g} --threads {args.threads} --out {args.out}",
            results,
            {"training": training},
        )
        console.print(f"wrote {args.out}")
    return 0


def _cmd_bench_soak(args: argparse.Namespace, console: Console) -> int:

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from rlnav.bench.soak import plot_soak, soak

    columns = (
        TextColumn("[bold]soak"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[mem]}"),
    )
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("soak", total=args.steps, mem="")

        def show(done: int, mib: float) -> None:
            progress.update(task, completed=done, mem=f"{mib:,.0f} MiB")

        result = soak(args.envs, args.steps, args.every, args.family, args.seed, show)
    console.print(
        f"{args.envs} envs, {result.steps[-1]:,} steps at {result.steps_per_s:,.0f} steps/s: "
        f"memory {result.rss_mib[0]:,.0f} -> {result.rss_mib[-1]:,.0f} MiB, "
        f"{result.growth:+.1%} after the warm-up (target: at most +5%)"
    )
    if args.out:
        out = Path(args.out)
        command = (
            f"rlnav bench soak --envs {args.envs} --steps {args.steps} --every {args.every} "
            f"--family {args.family} --seed {args.seed} --out {args.out}"
        )
        record = {
            "command": command,
            "envs": result.envs,
            "steps": result.steps,
            "rss_mib": result.rss_mib,
            "steps_per_s": result.steps_per_s,
            "growth_after_warmup": result.growth,
        }
        _write_json(out, record)
        plot_soak(result, out.with_suffix(".png"))
        console.print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


def _cmd_bench_worlds(args: argparse.Namespace, console: Console) -> int:

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from rlnav.sim.fuzz import fuzz_worlds

    families = args.families.split(",")
    reports = []
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, console=console) as progress:
        for family in families:
            task = progress.add_task(family, total=args.worlds)
            advance = functools.partial(progress.advance, task)
            reports.append(fuzz_worlds(family, args.worlds, args.seed, advance))
    for r in reports:
        console.print(
            f"{r.family}: {r.worlds:,} worlds, {len(r.inside)} starts overlapping an obstacle, "
            f"{len(r.impassable)} impassable routes; smallest start clearance "
            f"{r.min_start_clearance_m:.3f} m"
        )
    if args.out:
        out = Path(args.out)
        record = {
            "command": f"rlnav bench worlds --worlds {args.worlds} --families {args.families} "
            f"--seed {args.seed} --out {args.out}",
            "families": {
                r.family: {
                    "worlds": r.worlds,
                    "start_inside_obstacle": r.inside,
                    "impassable_route": r.impassable,
                    "min_start_clearance_m": r.min_start_clearance_m,
                }
                for r in reports
            },
        }
        _write_json(out, record)
        console.print(f"wrote {out}")
    return 1 if any(r.failures for r in reports) else 0


def _cmd_bench_fusion(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import FUSION_ALGOS, FUSION_BACKBONES, bench_fusion

    console.print(
        f"measuring: {args.repeats} interleaved passes of {args.seconds:g} s each, torch on "
        f"{args.threads} thread(s), windows of {args.frames} frames"
    )
    measured = bench_fusion(args.repeats, args.seconds, args.threads, args.frames)
    results = {m.name: m for m in measured}
    _print_measurements("rlnav bench fusion (median of passes)", results, console, ".2f")
    growth: dict[str, float] = {}
    for group in [f"{a} {b}" for a in FUSION_ALGOS for b in FUSION_BACKBONES]:
        one = results[f"{group}, none, 1 frame"].median
        for name, m in results.items():
            if name.startswith(f"{group},") and not name.endswith(", 1 frame"):
                growth[name] = m.median / one - 1.0
                console.print(
                    f"{name}: {growth[name]:+.0%} against the single frame (target: under +20%)"
                )
    if args.out:
        _write_bench(
            Path(args.out),
            f"rlnav bench fusion --repeats {args.repeats} --seconds {args.seconds:g} "
            f"--threads {args.threads} --frames {args.frames} --out {args.out}",
            results,
            {"growth_vs_one_frame": growth},
        )
        console.print(f"wrote {args.out}")
    return 0


def _write_json(path: Path, record: dict) -> None:
    """A benchmark's JSON record at ``path`` (its folder made, written atomically)."""
    import json

    from rlnav.core.files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(record, indent=2).encode())


def _write_bench(path: Path, command: str, results: dict, extra: dict) -> None:
    import platform

    record = {
        "command": command,
        "machine": f"{platform.machine()}, {platform.python_version()}",
        "results": {
            m.name: {"median": m.median, "values": m.values, "unit": m.unit}
            for m in results.values()
        },
        **extra,
    }
    _write_json(path, record)


def _cmd_data_collect(args: argparse.Namespace, console: Console) -> int:
    from rlnav.data.collect import CollectConfig, collect

    config = CollectConfig(
        family=args.family,
        split=args.split,
        frames=args.frames,
        seed=args.seed,
        window=args.window,
        height=args.size[0],
        width=args.size[1],
        cost=args.cost,
        frames_per_shard=args.frames_per_shard,
        heading_spread_deg=args.heading_spread,
        lateral_m=args.lateral,
        textured=not args.textureless,
    )
    collect(config, Path(args.out), resume=args.resume, console=console)
    return 0


def _cmd_data_demos(args: argparse.Namespace, console: Console) -> int:
    from rlnav.demos.record import DemoSpec, record_demos

    spec = DemoSpec(
        family=args.family,
        episodes=args.episodes,
        seed=args.seed,
        task=args.task,
        split=args.split,
        images=tuple(k for k in args.images.split(",") if k),
        size=args.size,
        expert=args.expert,
    )
    record_demos(spec, Path(args.out), console=console)
    return 0


def _cmd_data_stats(args: argparse.Namespace, console: Console) -> int:
    import json

    from rlnav.core.files import atomic_write
    from rlnav.data.format import FrameDataset
    from rlnav.data.stats import dataset_stats, plot_stats, print_stats

    root = Path(args.dataset)
    ds = FrameDataset.open(root)
    stats = dataset_stats(ds)
    print_stats(stats, console)
    console.print(f"content sha256 {ds.content_hash()} (meta.json and every array, byte for byte)")
    png = Path(args.out) if args.out else root / "label_distribution.png"
    plot_stats(stats, png)
    atomic_write(png.with_suffix(".json"), json.dumps(stats, indent=2).encode())
    console.print(f"wrote {png} and {png.with_suffix('.json')}")
    return 0


def _cmd_data_verify(args: argparse.Namespace, console: Console) -> int:
    from rlnav.data.format import FrameDataset

    ds = FrameDataset.open(Path(args.dataset))
    checked = ds.verify()  # a changed shard is a DatasetError naming it (exit 2)
    unchecked = len(ds.shards) - checked
    console.print(
        f"{args.dataset}: {checked} of {len(ds.shards)} shards hold what was written at collection"
        + (f"; {unchecked} predate digests (nothing to compare)" if unchecked else "")
        + f"; identity {ds.digest()}"
    )
    return 0


def _cmd_data_label_check(args: argparse.Namespace, console: Console) -> int:
    import json

    from rlnav.core.files import atomic_write
    from rlnav.data.label_check import COMPARISONS, label_agreement
    from rlnav.data.labels import CostParams

    table = Table(title="cost-label agreement with the rendered frame's label")
    table.add_column("family")
    for name in COMPARISONS:
        table.add_column(name)
    table.add_column("poses")
    rows = {}
    for family in args.families:
        a = label_agreement(
            family,
            worlds=args.worlds,
            poses_per_world=args.poses,
            seed=args.seed,
            params=CostParams.named(args.cost),
        )
        rows[family] = a
        table.add_row(family, *(f"{a[k]:.1%}" for k in COMPARISONS), f"{a['poses']:.0f}")
    console.print(table)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        command = (
            f"rlnav data label-check --families {' '.join(args.families)} --worlds "
            f"{args.worlds} --poses {args.poses} --seed {args.seed} --cost {args.cost} "
            f"--out {args.out}"
        )
        atomic_write(out, json.dumps({"command": command, "agreement": rows}, indent=2).encode())
        console.print(f"wrote {out}")
    return 0


def _cmd_data_import(args: argparse.Namespace, console: Console) -> int:
    from rlnav.data.labels import Intrinsics
    from rlnav.data.rgbd import (
        NYU_INTRINSICS,
        SEVEN_SCENES_INTRINSICS,
        import_rgbd,
        read_7scenes,
        read_nyu_mat,
        read_rgbd_folder,
        sha256_file,
    )

    given = [n for n in ("fx", "fy", "cx", "cy") if getattr(args, n) is not None]
    files: dict[str, str] = {}
    scale = args.depth_scale
    if args.kind == "nyu":
        ignored = [f"--{n}" for n in given]
        if args.depth_scale is not None:
            ignored.append("--depth-scale")
        if args.depth_encoding != "plain":
            ignored.append("--depth-encoding")
        if ignored:
            raise ConfigError(
                f"import-rgbd nyu: {', '.join(ignored)} cannot be used: the .mat file holds "
                "depth in metres, registered to the Kinect colour camera (fx 518.86)"
            )
        count, frames = read_nyu_mat(Path(args.source))
        k = NYU_INTRINSICS
        files[Path(args.source).name] = sha256_file(Path(args.source))
    else:
        if args.kind == "7scenes":
            values = {
                n: getattr(SEVEN_SCENES_INTRINSICS, n)
                if getattr(args, n) is None
                else getattr(args, n)
                for n in ("fx", "fy", "cx", "cy")
            }
            k = Intrinsics(**values)
            scale = 1000.0 if scale is None else scale
            count, frames = read_7scenes(Path(args.source), scale)
        else:
            missing = [n for n in ("fx", "fy", "cx", "cy") if n not in given]
            if missing:
                raise ConfigError(
                    f"import-rgbd folder needs the intrinsics: --{', --'.join(missing)}"
                )
            if scale is None:
                scale = 1000.0 if args.depth_encoding == "sunrgbd" else 5000.0
            count, frames = read_rgbd_folder(Path(args.source), scale, args.depth_encoding)
            k = Intrinsics(args.fx, args.fy, args.cx, args.cy)
        for name in ("fx", "fy"):
            if not getattr(k, name) > 0:
                raise ConfigError(f"--{name} {getattr(k, name)}: must be positive (pixels)")
    import_rgbd(
        count,
        frames,
        k,
        Path(args.out),
        source=f"{args.kind}:{Path(args.source).name}",
        size=args.size,
        cost=args.cost,
        overwrite=args.overwrite,
        console=console,
        depth_scale=scale,
        depth_encoding=args.depth_encoding,
        source_files=files,
        split=args.split,
    )
    return 0


def _cmd_train(args: argparse.Namespace, console: Console) -> int:
    from rlnav.perception.registry import get_backbone

    try:
        get_backbone(args.backbone)  # before any data is collected
    except KeyError as exc:  # unknown backbone: the message lists the known ones
        raise ConfigError(str(exc.args[0])) from None
    bad = [kv for kv in args.set if "=" not in kv]
    if bad:
        raise ConfigError(f"--set {bad[0]}: expected KEY=VALUE, e.g. --set epochs=3")
    overrides = dict(kv.split("=", 1) for kv in args.set)
    parsed = {k: _yaml_value(v) for k, v in overrides.items()}
    if args.fast:
        parsed["reproducible"] = False
    for key in ("frames", "fusion"):  # shortcuts of --set
        if getattr(args, key) is not None:
            parsed[key] = getattr(args, key)
    recipe = Path(args.recipe) if args.recipe else None
    from rlnav.algos.registry import get_algo

    algo = get_algo(args.algo)
    cfg = algo.load_config(recipe, parsed)
    out = (
        Path(args.out)
        if args.out
        else algo.default_out(args.backbone.replace(":", "."), cfg, args.seed)
    )
    algo.train_run(args.backbone, args.seed, out, cfg, args.resume, console)
    return 0


def _cmd_select_checkpoint(args: argparse.Namespace, console: Console) -> int:
    from rlnav.algos.bc.select import select_checkpoint
    from rlnav.core.torch_setup import torch_settings

    if not 1 <= args.episodes <= 100000:
        raise ConfigError(f"--episodes {args.episodes}: expected 1..100000")
    with torch_settings(1, deterministic=True, reproducible=not args.fast):
        select_checkpoint(Path(args.output_dir), args.episodes, console)
    return 0


def _cmd_eval_offline(args: argparse.Namespace, console: Console) -> int:
    from rlnav.eval.offline import evaluate_run

    data = args.data
    if data is None:  # the run's family, this split: collected on first use
        import re

        from rlnav.algos.supervised.train import ensure_dataset
        from rlnav.runs.schema import read_record
        from rlnav.world.config import known_families

        if args.run == "random":
            raise ConfigError("eval-offline random needs --data (a labelled dataset)")
        record = read_record(Path(args.run))
        cfg_path = Path(args.run) / "config.json"
        recipe = record["recipe"]
        family, seed = recipe.get("family"), recipe.get("data_seed")
        if record["algo"] != "supervised" or not isinstance(seed, int):
            raise ConfigError(
                f"{cfg_path}: a {record['algo']} run records no supervised dataset; "
                "give --data (a labelled dataset, e.g. from rlnav data collect)"
            )
        if not (isinstance(family, str) and re.fullmatch(r"[a-z0-9_-]+", family)) or (
            family not in known_families()
        ):
            raise ConfigError(
                f"{cfg_path}: key 'recipe.family' = {family!r} is not a built-in family name, "
                "so no dataset location follows from it; give --data"
            )
        data = f"data/{family}-{args.split}"
        ensure_dataset(data, family, args.split, 2000, seed + 2, console)
    r = evaluate_run(
        args.run, Path(data), Path(args.out) if args.out else None, seed=args.seed, split=args.split
    )
    table = Table(title=f"{r['variant']} seed {r['seed']} on {data} ({r['frames']} frames)")
    for col in ("accuracy", "top-2", "safe", "safe@2m"):
        table.add_column(col)
    table.add_row(*(f"{100 * r[k]:.2f}" for k in ("accuracy", "top2_accuracy", "safe", "safe2m")))
    console.print(table)
    conf = Table(title="confusion (rows: label, columns: prediction)")
    conf.add_column("")
    from rlnav.sim.primitives import DEFAULT_PRIMITIVES

    for name in DEFAULT_PRIMITIVES.names:
        conf.add_column(name)
    for name, row in zip(DEFAULT_PRIMITIVES.names, r["confusion"], strict=True):
        conf.add_row(name, *(str(v) for v in row))
    console.print(conf)
    if "geometry" in r:
        console.print("stage 1: " + ", ".join(f"{k} {v:.3f}" for k, v in r["geometry"].items()))
    return 0


def _cmd_eval(args: argparse.Namespace, console: Console) -> int:
    from rlnav.eval.closed_loop import EvalSpec
    from rlnav.eval.run import (
        evaluate_in_workers,
        evaluate_targets,
        print_summary,
        record_videos,
        resolve_all,
        write_results,
    )

    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    families = args.family or ["corridor", "office", "clutter", "mixed"]
    for family in families:
        load_family(family)  # a bad name fails before anything runs
    cores = len(os.sched_getaffinity(0))
    if not 1 <= args.workers <= cores:
        raise ConfigError(
            f"--workers must be 1 to {cores} (the cores this process may use), got {args.workers}"
        )
    policies = resolve_all(args.targets)  # every target checked before work starts
    specs = [EvalSpec(f, args.task, args.split, args.episodes, args.seed) for f in families]
    if args.workers > 1:
        episodes = evaluate_in_workers(
            args.targets, specs, console, args.workers, reproducible=not args.fast
        )
    else:
        episodes = evaluate_targets(policies, specs, console, reproducible=not args.fast)
    command = (
        "rlnav eval "
        + " ".join(args.targets)
        + "".join(f" --family {f}" for f in families)
        + f" --task {args.task} --split {args.split}"
        + f" --episodes {args.episodes} --seed {args.seed}"
    )
    rows = write_results(episodes, Path(args.out), command)
    print_summary(rows, console)
    if args.video:
        for path in record_videos(policies, specs[0], Path(args.video)):
            console.print(f"video -> {path}")
    console.print(
        f"wrote {args.out}/episodes.jsonl, summary.json, summary.md, trajectories.png, success.png"
    )
    return 0


def _cmd_curves(args: argparse.Namespace, console: Console) -> int:
    from rlnav.eval.figures import learning_curves

    try:  # each run's files checked by the readers (rlnav.eval.figures.read_evaluations)
        path = learning_curves([Path(r) for r in args.runs], Path(args.out), args.metric, args.x)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    console.print(f"wrote {path}")
    return 0


def _cmd_paper_table(args: argparse.Namespace, console: Console) -> int:
    from rlnav.eval.paper_table import build_table

    build_table(Path(args.runs), Path(args.out))
    console.print((Path(args.out) / "table.md").read_text())
    console.print(f"wrote {args.out}/table.md, table.json, table.png")
    return 0


def _yaml_value(text: str) -> object:
    """A ``--set`` value as YAML reads it (3 -> int, true -> bool); otherwise the text."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str):  # YAML 1.1 reads 1e-3 (no dot) as text; a number was meant
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _cmd_compare(args: argparse.Namespace, console: Console) -> int:
    from rlnav.compare import run_compare

    run_compare(
        Path(args.out),
        episodes=args.episodes,
        seed=args.seed,
        console=console,
        supervised_frames=args.supervised_frames,
        supervised_epochs=args.supervised_epochs,
        supervised_seeds=args.seeds,
        reproducible=not args.fast,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``rlnav`` command."""
    parser = argparse.ArgumentParser(prog="rlnav", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    tr = sub.add_parser("train", help="train a policy")
    tr.add_argument("--algo", required=True, choices=known_algos())
    tr.add_argument(
        "--backbone", required=True, help="registered name, entry point or package.module:Class"
    )
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", default=None, help="run folder (default runs/ALGO/BACKBONE-seedS)")
    tr.add_argument("--recipe", default=None, help="recipe YAML (default policies/ALGO.yaml)")
    tr.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a recipe setting, e.g. --set epochs=3",
    )
    tr.add_argument(
        "--frames", type=int, default=None, help="frames per decision K (--set frames=K)"
    )
    tr.add_argument(
        "--fusion", default=None, help="none, stack, late or gru: how K frames are joined"
    )
    tr.add_argument("--resume", action="store_true", help="continue an interrupted run")
    tr.add_argument("--fast", action="store_true", help=FAST_HELP)
    tr.set_defaults(func=_cmd_train)

    cl = sub.add_parser(
        "eval",
        help="closed loop: runs and reference policies on the same held-out episodes",
        formatter_class=_DefaultsHelp,
    )
    cl.add_argument(
        "targets",
        nargs="+",
        help="run folders (several seeds of one algo pool into one row) or "
        "random / straight / route-follower / expert",
    )
    cl.add_argument(
        "--family",
        action="append",
        default=None,
        help="world family (repeat for several; default: corridor office clutter mixed)",
    )
    cl.add_argument("--task", default="route", choices=("route", "roam"))
    cl.add_argument("--split", default="test", choices=("train", "val", "test"))
    cl.add_argument("--episodes", type=int, default=20, help="episodes per family")
    cl.add_argument("--seed", type=int, default=0, help="start seed of episode 0")
    cl.add_argument("--out", default="runs/eval", help="output folder")
    cl.add_argument(
        "--video",
        default=None,
        help="also write an MP4 of the first episode here, one per policy for several "
        "(the policy's name after the file's stem)",
    )
    cl.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes flying episodes side by side (one torch thread each; the numbers do "
        "not depend on it); at most the number of cores",
    )
    cl.add_argument("--fast", action="store_true", help=FAST_HELP)
    cl.set_defaults(func=_cmd_eval)

    cu = sub.add_parser("curves", help="learning curves of runs (their evaluations.csv)")
    cu.add_argument("runs", nargs="+", help="run folders with evaluations.csv")
    cu.add_argument("--metric", default="success", choices=("success", "route_progress"))
    cu.add_argument("--x", default="steps", choices=("steps", "round"), help="round: DAgger")
    cu.add_argument("--out", required=True, help="PNG file to write")
    cu.set_defaults(func=_cmd_curves)

    sel = sub.add_parser(
        "select-checkpoint",
        help="rlnav's closed-loop model selection over a lerobot-train run's checkpoints",
    )
    sel.add_argument("output_dir", help="lerobot-train's --output_dir (an rlnav_bc run)")
    sel.add_argument("--episodes", type=int, default=10, help="validation episodes (BC's default)")
    sel.add_argument("--fast", action="store_true", help="CPU-dependent kernels (faster)")
    sel.set_defaults(func=_cmd_select_checkpoint)

    ev = sub.add_parser("eval-offline", help="the paper's offline table for a run")
    ev.add_argument("run", help="a run folder, or 'random' for uniform predictions")
    ev.add_argument(
        "--data",
        default=None,
        help="labelled dataset (default data/FAMILY-SPLIT, collected if absent)",
    )
    ev.add_argument("--split", default="test", choices=("train", "val", "test"))
    ev.add_argument("--seed", type=int, default=0, help="for 'random'")
    ev.add_argument("--out", default=None, help="output folder (default: the run folder)")
    ev.set_defaults(func=_cmd_eval_offline)
    pt = sub.add_parser("paper-table", help="the paper's comparison over seeds")
    pt.add_argument("runs", help="folder of VARIANT-seedS runs with eval_test.json")
    pt.add_argument("--out", required=True)
    pt.set_defaults(func=_cmd_paper_table)

    compare = sub.add_parser("compare", help="the main job: gallery + closed-loop comparison")
    compare.add_argument("--out", default="results/quickstart", help="output folder")
    compare.add_argument("--episodes", type=int, default=25, help="test worlds per family")
    compare.add_argument("--seed", type=int, default=0)
    compare.add_argument(
        "--supervised-frames",
        type=int,
        default=1500,
        help="training frames for the supervised policies (0: skip them)",
    )
    compare.add_argument("--supervised-epochs", type=int, default=6)
    compare.add_argument(
        "--seeds", type=int, default=3, help="training seeds per supervised policy (default 3)"
    )
    compare.add_argument("--fast", action="store_true", help=FAST_HELP)
    compare.set_defaults(func=_cmd_compare)

    doc = sub.add_parser(
        "doctor",
        help="does this machine reproduce the committed numbers? (machine record + goldens)",
    )
    doc.add_argument(
        "--layers",
        default=None,
        help="comma-separated golden layers to check (default: all; see rlnav/repro/goldens.py)",
    )
    doc.add_argument("--json", default=None, help="also write the record and digests here")
    doc.add_argument(
        "--against",
        default=None,
        help="compare with another machine's --json record instead of the committed goldens",
    )
    doc.set_defaults(func=_cmd_doctor)

    env = sub.add_parser("env", help="inspect the envs").add_subparsers(
        dest="env_command", required=True
    )
    env.add_parser("list", help="registered envs").set_defaults(func=_cmd_env_list)
    show = env.add_parser("show", help="top-down view beside RGB, depth and normals")
    show.add_argument("family", help="family name or a family YAML file")
    show.add_argument("--seed", type=int, default=None, help="world seed (default: split start)")
    show.add_argument("--split", default="train", choices=("train", "val", "test"))
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--size", type=_size, default=(64, 80), help="camera HxW (default 64x80)")
    show.add_argument("--textureless", action="store_true")
    show.add_argument("--moving-obstacles", type=int, default=0)
    show.set_defaults(func=_cmd_env_show)

    bench = sub.add_parser("bench", help="benchmarks").add_subparsers(
        dest="bench_command", required=True
    )
    benv = bench.add_parser("env", help="frames/s and env steps/s")
    benv.add_argument("--repeats", type=int, default=3)
    benv.add_argument("--seconds", type=float, default=1.0, help="length of each pass")
    benv.add_argument("--out", default=None, help="also write the results to this JSON file")
    benv.set_defaults(func=_cmd_bench_env)
    blab = bench.add_parser("labels", help="labels/s and dataset read frames/s")
    blab.add_argument("--repeats", type=int, default=3)
    blab.add_argument("--seconds", type=float, default=1.0, help="length of each pass")
    blab.add_argument("--out", default=None, help="also write the results to this JSON file")
    blab.set_defaults(func=_cmd_bench_labels)

    blearn = bench.add_parser("learn", help="PPO env steps/s per backbone, and the env's cost")
    blearn.add_argument("--updates", type=int, default=2, help="timed PPO updates per config")
    blearn.add_argument("--out", default=None, help="also write the results to this JSON file")
    blearn.set_defaults(func=_cmd_bench_learn)

    bbc = bench.add_parser("bc", help="BC samples/s and data-wait share (rlnav, LeRobot reading)")
    bbc.add_argument("--demos", default=None, help="demo dataset (default: 30 corridor episodes)")
    bbc.add_argument("--steps", type=int, default=30)
    bbc.add_argument("--batch-size", type=int, default=64)
    bbc.add_argument("--out", default=None, help="JSON file for the results")
    bbc.set_defaults(func=_cmd_bench_bc)
    bper = bench.add_parser("perception", help="two-stage latency and training throughput")
    bper.add_argument("--repeats", type=int, default=3)
    bper.add_argument("--seconds", type=float, default=1.0, help="length of each pass")
    bper.add_argument("--threads", type=int, default=2, help="torch threads")
    bper.add_argument("--out", default=None, help="also write the results to this JSON file")
    bper.set_defaults(func=_cmd_bench_perception)
    bfus = bench.add_parser("fusion", help="closed-loop decision latency per fusion, 1 vs K frames")
    bfus.add_argument("--repeats", type=int, default=3)
    bfus.add_argument("--seconds", type=float, default=1.0, help="length of each pass")
    bfus.add_argument("--threads", type=int, default=1, help="torch threads (eval workers use 1)")
    bfus.add_argument("--frames", type=int, default=4, help="window length of the fusions")
    bfus.add_argument("--out", default=None, help="also write the results to this JSON file")
    bfus.set_defaults(func=_cmd_bench_fusion)

    bwor = bench.add_parser("worlds", help="fuzz world generation: start poses, passable routes")
    bwor.add_argument("--worlds", type=int, default=10_000, help="resets per family")
    bwor.add_argument("--families", default="corridor,office,clutter,mixed")
    bwor.add_argument("--seed", type=int, default=0)
    bwor.add_argument("--out", default=None, help="also write the results to this JSON file")
    bwor.set_defaults(func=_cmd_bench_worlds)
    bsoak = bench.add_parser("soak", help="memory of vector envs stepped for a long time")
    bsoak.add_argument("--envs", type=int, default=8, help="subprocess envs")
    bsoak.add_argument("--steps", type=int, default=1_000_000, help="env steps, all envs")
    bsoak.add_argument("--every", type=int, default=10_000, help="steps between memory samples")
    bsoak.add_argument("--family", default="mixed")
    bsoak.add_argument("--seed", type=int, default=0)
    bsoak.add_argument("--out", default=None, help="JSON file (and a PNG plot beside it)")
    bsoak.set_defaults(func=_cmd_bench_soak)

    data = sub.add_parser("data", help="labelled datasets").add_subparsers(
        dest="data_command", required=True
    )
    col = data.add_parser("collect", help="render labelled frames in a family's worlds")
    col.add_argument("--family", required=True, help="family name or a family YAML file")
    col.add_argument("--split", required=True, choices=("train", "val", "test"))
    col.add_argument("--frames", type=int, required=True)
    col.add_argument("--seed", type=int, default=0)
    col.add_argument("--out", required=True, help="dataset folder")
    col.add_argument("--window", type=int, default=1, help="frames per random-walk window (K)")
    col.add_argument("--size", type=_size, default=(64, 80), help="camera HxW (default 64x80)")
    col.add_argument("--cost", default="authors", choices=("authors", "paper"))
    col.add_argument("--frames-per-shard", type=int, default=256)
    col.add_argument(
        "--heading-spread",
        type=float,
        default=60.0,
        help="poses face the route within this many degrees",
    )
    col.add_argument(
        "--lateral", type=float, default=0.8, help="poses lie within this many metres of the route"
    )
    col.add_argument("--textureless", action="store_true")
    col.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    col.set_defaults(func=_cmd_data_collect)
    dm = data.add_parser("demos", help="expert demonstrations as a LeRobot dataset")
    dm.add_argument("--expert", default="privileged", choices=("privileged",))
    dm.add_argument("--family", required=True, help="family name or a family YAML file")
    dm.add_argument("--episodes", type=int, required=True)
    dm.add_argument("--seed", type=int, default=0)
    dm.add_argument("--task", default="route", choices=("route", "roam"))
    dm.add_argument("--split", default="train", choices=("train", "val", "test"))
    dm.add_argument("--images", default="rgb", help="rgb plus optionally depth,normal")
    dm.add_argument("--size", type=_size, default=(64, 80), help="camera HxW (default 64x80)")
    dm.add_argument("--out", required=True, help="dataset root (a rerun resumes)")
    dm.set_defaults(func=_cmd_data_demos)
    st = data.add_parser("stats", help="label distribution table and bar chart")
    st.add_argument("dataset")
    st.add_argument("--out", default=None, help="PNG (default DATASET/label_distribution.png)")
    st.set_defaults(func=_cmd_data_stats)
    ver = data.add_parser(
        "verify", help="check every shard against the digest written with it at collection"
    )
    ver.add_argument("dataset")
    ver.set_defaults(func=_cmd_data_verify)
    chk = data.add_parser("label-check", help="rendered labels vs labels from true geometry")
    chk.add_argument("--families", nargs="+", default=["corridor", "office", "clutter"])
    chk.add_argument("--worlds", type=int, default=4)
    chk.add_argument("--poses", type=int, default=25, help="poses per world")
    chk.add_argument("--seed", type=int, default=0)
    chk.add_argument("--cost", default="authors", choices=("authors", "paper"))
    chk.add_argument("--out", default=None, help="also write the table to this JSON file")
    chk.set_defaults(func=_cmd_data_label_check)
    imp = data.add_parser(
        "import-rgbd",
        help="real RGB-D frames into the dataset format",
        formatter_class=_DefaultsHelp,
    )
    imp.add_argument(
        "kind",
        choices=("nyu", "folder", "7scenes"),
        help="nyu: nyu_depth_v2_labeled.mat; folder: DIR/rgb (or image) + DIR/depth, paired by "
        "name or TUM timestamp; 7scenes: frame-N.color.png + frame-N.depth.png",
    )
    imp.add_argument("source", help="the .mat file or the folder")
    imp.add_argument("--out", required=True, help="dataset folder to write")
    imp.add_argument("--size", type=_size, default="64x80", help="HxW of the dataset")
    imp.add_argument(
        "--cost", default="authors", choices=("authors", "paper"), help="cost label variant"
    )
    imp.add_argument(
        "--split",
        default="test",
        choices=("train", "val", "test"),
        help="the split the frames are recorded as",
    )
    imp.add_argument(
        "--depth-scale",
        type=float,
        default=None,
        help="depth image value per metre (default: folder 5000 as TUM, 1000 with "
        "--depth-encoding sunrgbd, 7scenes 1000; nyu: metres already)",
    )
    imp.add_argument(
        "--depth-encoding",
        default="plain",
        choices=("plain", "sunrgbd"),
        help="sunrgbd: SUN RGB-D's 3-bit-rotated 16-bit values",
    )
    for name in ("fx", "fy", "cx", "cy"):
        imp.add_argument(
            f"--{name}",
            type=float,
            default=None,
            help="intrinsics in pixels (folder: required; 7scenes: 585/585/320/240)",
        )
    imp.add_argument(
        "--overwrite", action="store_true", help="replace an existing rlnav dataset at --out"
    )
    imp.set_defaults(func=_cmd_data_import)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: run a subcommand; user errors exit 2 with one line, no traceback."""
    from rlnav.core.process_env import apply_reproducible_env

    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)  # cleanup handlers run, as on Ctrl-C
    if args.command not in ("bench",) and not getattr(args, "fast", False):
        # Before anything imports torch: ATen's and MKL's kernels are fixed per process.
        apply_reproducible_env()
    from rlnav.core.files import disk_full, hold_output, sweep_temporaries
    from rlnav.data.format import DatasetError
    from rlnav.runs.schema import RunError
    from rlnav.sim.env import InvalidActionError
    from rlnav.world.world import WorldGenerationError

    console = Console(width=max(Console().width, 110))
    try:
        with contextlib.ExitStack() as held:
            if getattr(args, "out", None):
                held.enter_context(hold_output(Path(args.out)))  # one writer per --out
                sweep_temporaries(Path(args.out))  # what an earlier, killed run of it left
            return int(args.func(args, console))
    except (
        ConfigError,
        DatasetError,
        WorldGenerationError,
        InvalidActionError,
        RunError,
        FileNotFoundError,
    ) as exc:
        print(f"rlnav: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except Exception as exc:  # an output path unwritable, under a file, a full disk, ...
        # A full disk reaches rlnav as an OSError(ENOSPC) from its own writers, or as whatever
        # a library's writer raises (pyarrow, LeRobot); both are one line naming the place.
        full = disk_full(Path(args.out), exc) if getattr(args, "out", None) else None
        if full is not None:
            exc = full
        elif not isinstance(exc, OSError) or (exc.filename is None and exc.errno is None):
            raise
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"rlnav: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("rlnav: interrupted; finished parts are kept (see --resume)", file=sys.stderr)
        return EXIT_INTERRUPTED


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
