"""``rlnav bench ...``: the speed and memory benchmarks."""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import Any

from rich.console import Console

from rlnav.cli.common import command_line, print_measurements, write_bench, write_json


def _write_if_asked(
    args: argparse.Namespace, results: Any, extra: dict[str, Any], console: Console
) -> None:
    """With ``--out``: the measurements, ``extra`` and the command line as its JSON file."""
    if args.out:
        write_bench(Path(args.out), command_line(args), results, extra)
        console.print(f"wrote {args.out}")


def _cmd_bench_env(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import (
        PAIRED_BUILDING_RATIO,
        PAIRS_PER_PROCESS,
        bench_env,
        nested_median_interval,
    )

    console.print(
        f"measuring: {args.repeats} interleaved passes of {args.seconds:g} s each, one process "
        "on one core"
    )
    results = {m.name: m for m in bench_env(args.repeats, args.seconds)}
    print_measurements("rlnav bench env (median of passes)", results, console)
    doom = results.get("vizdoom basic 160x120 (rgb+depth)")
    ratio = None
    if doom is None:
        console.print("ViZDoom not installed (uv sync --extra bench): no same-run ratio")
    else:
        ratio = results["render 120x160 (rgb+depth+normal)"].median / doom.median
        console.print(
            f"ratio rlnav 120x160 render / ViZDoom 160x120 rgb+depth: {ratio:.2f} (target >= 1.0)"
        )
    paired = results[PAIRED_BUILDING_RATIO]
    low, high = nested_median_interval(paired.values, PAIRS_PER_PROCESS)
    processes = len(paired.values) // PAIRS_PER_PROCESS
    console.print(
        f"building / corridor worlds frame rate (64x80, {len(paired.values)} pairs of passes in "
        f"{processes} fresh processes): median {paired.median:.3f}, 95% interval {low:.3f} to "
        f"{high:.3f} over processes and pairs (target >= 1.0)"
    )
    extra = {
        "ratio_render_120x160_vs_vizdoom": ratio,
        "ratio_render_building_vs_corridor": {
            "median": paired.median,
            "low": low,
            "high": high,
            "processes": processes,
        },
    }
    _write_if_asked(args, results, extra, console)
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
    print_measurements("rlnav bench learn", results, console)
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
    _write_if_asked(args, results, ratios, console)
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
    print_measurements("rlnav bench bc", results, console, fmt=",.2f")
    ratios = {
        f"{config}: rlnav / lerobot samples/s": row["rlnav samples/s"] / row["lerobot samples/s"]
        for config, row in rates.items()
    }
    for k, v in ratios.items():
        console.print(f"{k}: {v:.2f}")
    _write_if_asked(args, results, ratios, console)
    return 0


def _cmd_bench_labels(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import bench_labels

    console.print(
        f"measuring: {args.repeats} interleaved passes of {args.seconds:g} s each, "
        "one process (a 1,024-frame dataset is collected first)"
    )
    results = {m.name: m for m in bench_labels(args.repeats, args.seconds)}
    print_measurements("rlnav bench labels (median of passes)", results, console)
    rate = results["labels 64x80, batch 64 (authors cost)"].median
    console.print(f"labels/s vs target 1,000: ratio {rate / 1000:.2f}")
    for size, target in (("64x80", 100), ("480x640", 10)):
        got = results[f"import-rgbd 640x480 PNG pairs -> {size}"].median
        console.print(f"import-rgbd to {size}: {got:,.1f} frames/s vs target {target}")
    _write_if_asked(args, results, {}, console)
    return 0


def _cmd_bench_perception(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.stages import bench_perception

    console.print(
        f"measuring: {args.repeats} interleaved passes, torch on {args.threads} "
        "threads, then a short two-stage training run"
    )
    measured, training = bench_perception(args.repeats, args.seconds, args.threads)
    results = {m.name: m for m in measured}
    print_measurements("rlnav bench perception (median of passes)", results, console, ".2f")
    for batch, target in ((1, 10.0), (64, 2.0)):
        chain = results[f"two-stage chain, batch {batch}"].median
        ref = results[f"AlexNet-widths reference, batch {batch}"].median
        console.print(
            f"batch {batch}: chain {chain:.2f} ms/frame (target < {target:g}), "
            f"{chain / ref:.2f}x the AlexNet-widths reference"
        )
    for k, v in training.items():
        ratio = "cost" in k or "gain" in k
        text = f"{v:.1%}" if "share" in k else (f"{v:.2f}x" if ratio else f"{v:,.0f}")
        console.print(f"{k}: {text}")
    _write_if_asked(args, results, {"training": training}, console)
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
        command = command_line(args)
        record = {
            "command": command,
            "envs": result.envs,
            "steps": result.steps,
            "rss_mib": result.rss_mib,
            "steps_per_s": result.steps_per_s,
            "growth_after_warmup": result.growth,
        }
        write_json(out, record)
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
            "command": command_line(args),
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
        write_json(out, record)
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
    print_measurements("rlnav bench fusion (median of passes)", results, console, ".2f")
    growth: dict[str, float] = {}
    for group in [f"{a} {b}" for a in FUSION_ALGOS for b in FUSION_BACKBONES]:
        one = results[f"{group}, none, 1 frame"].median
        for name, m in results.items():
            if name.startswith(f"{group},") and not name.endswith(", 1 frame"):
                growth[name] = m.median / one - 1.0
                console.print(
                    f"{name}: {growth[name]:+.0%} against the single frame (target: under +20%)"
                )
    _write_if_asked(args, results, {"growth_vs_one_frame": growth}, console)
    return 0


def _cmd_bench_table(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench.tables import write_bench_markdown

    for name in args.records:
        console.print(f"wrote {write_bench_markdown(Path(name))}")
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """This group's subcommands."""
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
    btab = bench.add_parser("table", help="a benchmark's JSON record as Markdown (NAME.md)")
    btab.add_argument("records", nargs="+", help="JSON files an `rlnav bench --out` wrote")
    btab.set_defaults(func=_cmd_bench_table)


