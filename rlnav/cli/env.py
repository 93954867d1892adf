"""``rlnav env list | show | gallery``: the registered envs and a look at their worlds."""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

from rlnav.cli.common import size_arg
from rlnav.world.config import ConfigError, load_family


def _cmd_env_list(args: argparse.Namespace, console: Console) -> int:
    from rlnav import ENV_IDS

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
    from rlnav.sim.settings import MAX_IMAGE_PX, MAX_MOVING
    from rlnav.sim.viz import save_png, world_sheet
    from rlnav.world.config import checked_whole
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


def _cmd_env_gallery(args: argparse.Namespace, console: Console) -> int:
    from rlnav.sim.viz import family_gallery, save_png
    from rlnav.world.config import known_families

    # default: the route families as `rlnav compare` shows them, then the flight test's
    last = ("mixed", "building")
    families = (
        args.families.split(",")
        if args.families
        else [f for f in known_families() if f not in last] + list(last)
    )
    for family in families:
        load_family(family)  # an unknown name is one line before anything is drawn
    path = save_png(args.out, family_gallery(families, args.split))
    console.print(f"wrote {path} ({len(families)} families: {', '.join(families)})")
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """This group's subcommands."""
    env = sub.add_parser("env", help="inspect the envs").add_subparsers(
        dest="env_command", required=True
    )
    env.add_parser("list", help="registered envs").set_defaults(func=_cmd_env_list)
    show = env.add_parser("show", help="top-down view beside RGB, depth and normals")
    show.add_argument("family", help="family name or a family YAML file")
    show.add_argument("--seed", type=int, default=None, help="world seed (default: split start)")
    show.add_argument("--split", default="train", choices=("train", "val", "test"))
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--size", type=size_arg, default=(64, 80), help="camera HxW (default 64x80)")
    show.add_argument("--textureless", action="store_true")
    show.add_argument("--moving-obstacles", type=int, default=0)
    show.set_defaults(func=_cmd_env_show)
    gallery = env.add_parser("gallery", help="one world of every family, each as env show draws it")
    gallery.add_argument("--out", required=True, help="PNG file to write")
    gallery.add_argument("--families", default="", help="comma-separated (default: every built-in)")
    gallery.add_argument("--split", default="test", choices=("train", "val", "test"))
    gallery.set_defaults(func=_cmd_env_gallery)


