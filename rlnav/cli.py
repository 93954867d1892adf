"""The ``rlnav`` command.

    rlnav compare                          the main job: gallery + closed-loop comparison
    rlnav env list                         registered envs and their families
    rlnav env show FAMILY --seed N --out FILE.png
    rlnav bench env                        frames/s and steps/s (ViZDoom beside, if installed)

User errors (bad names, files, keys, values) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rlnav.world.config import ConfigError

EXIT_USER_ERROR = 2


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} must look like HxW, e.g. 64x80") from None
    if h < 1 or w < 1:
        raise argparse.ArgumentTypeError(f"size {text!r} must be positive")
    return h, w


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
    from rlnav.camera import CameraSpec
    from rlnav.viz import save_png, world_sheet
    from rlnav.world.config import load_family
    from rlnav.world.families import generate_world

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


def _cmd_bench_env(args: argparse.Namespace, console: Console) -> int:
    from rlnav.bench import bench_env

    console.print(
        f"measuring: {args.repeats} interleaved passes of {args.seconds:g} s each, one process"
    )
    results = {m.name: m for m in bench_env(args.repeats, args.seconds)}
    table = Table(title="rlnav bench env (median of passes)")
    for col in ("benchmark", "median", "range", "unit"):
        table.add_column(col)
    for m in results.values():
        table.add_row(
            m.name, f"{m.median:,.0f}", f"{min(m.values):,.0f}-{max(m.values):,.0f}", m.unit
        )
    console.print(table)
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
        _write_bench(Path(args.out), args, results, ratio)
        console.print(f"wrote {args.out}")
    return 0


def _write_bench(path: Path, args: argparse.Namespace, results: dict, ratio: float | None) -> None:
    import json
    import platform

    from rlnav.viz import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "command": f"rlnav bench env --repeats {args.repeats} --seconds {args.seconds:g} "
        f"--out {path}",
        "machine": f"{platform.machine()}, {platform.python_version()}",
        "results": {
            m.name: {"median": m.median, "values": m.values, "unit": m.unit}
            for m in results.values()
        },
        "ratio_render_120x160_vs_vizdoom": ratio,
    }
    atomic_write(path, json.dumps(record, indent=2).encode())


def _cmd_compare(args: argparse.Namespace, console: Console) -> int:
    from rlnav.compare import run_compare

    run_compare(Path(args.out), episodes=args.episodes, seed=args.seed, console=console)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``rlnav`` command."""
    parser = argparse.ArgumentParser(prog="rlnav", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    compare = sub.add_parser("compare", help="the main job: gallery + closed-loop comparison")
    compare.add_argument("--out", default="results/quickstart", help="output folder")
    compare.add_argument("--episodes", type=int, default=25, help="test worlds per family")
    compare.add_argument("--seed", type=int, default=0)
    compare.set_defaults(func=_cmd_compare)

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
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: run a subcommand; user errors exit 2 with one line, no traceback."""
    from rlnav.env import InvalidActionError
    from rlnav.world.world import WorldGenerationError

    args = build_parser().parse_args(argv)
    console = Console(width=max(Console().width, 110))
    try:
        return int(args.func(args, console))
    except (ConfigError, WorldGenerationError, InvalidActionError, FileNotFoundError) as exc:
        print(f"rlnav: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR


if __name__ == "__main__":
    sys.exit(main())
