"""``rlnav data ...``: labelled datasets, demonstrations, RGB-D import and their checks."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rlnav.cli.common import DefaultsHelp, command_line, size_arg
from rlnav.world.config import ConfigError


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
        map=args.map,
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

    if (Path(args.dataset) / "meta" / "info.json").exists():  # a LeRobot demo dataset
        return _verify_demos(Path(args.dataset), console)
    ds = FrameDataset.open(Path(args.dataset))
    checked = ds.verify()  # a changed shard is a DatasetError naming it (exit 2)
    unchecked = len(ds.shards) - checked
    console.print(
        f"{args.dataset}: {checked} of {len(ds.shards)} shards hold what was written at collection"
        + (f"; {unchecked} predate digests (nothing to compare)" if unchecked else "")
        + f"; identity {ds.digest()}"
    )
    return 0


def _verify_demos(root: Path, console: Console) -> int:
    from rlnav.demos.content import verify_content
    from rlnav.demos.schema import check_demos

    check_demos(root)
    content, checked = verify_content(root)  # a changed file is a DatasetError naming it
    said = (
        "every file holds what the recording wrote"
        if checked
        else "no meta/rlnav_content.json (recorded before it, or a lerobot-edit-dataset copy): "
        "nothing to compare"
    )
    console.print(f"{root}: {said}; content sha256 {content}")
    return 0


def _cmd_data_show(args: argparse.Namespace, console: Console) -> int:
    from rlnav.demos.show import episode_figure, read_episode

    root = Path(args.dataset)
    ep = read_episode(root, args.episode)
    out = Path(args.out) if args.out else root / f"episode_{args.episode}.png"
    episode_figure(ep, out)
    changed = int((ep.flown != ep.action).sum())
    console.print(
        f"wrote {out} (episode {args.episode}: world {ep.world_seed}, {len(ep.action)} "
        f"decisions, {'success' if ep.success else 'failure'}"
        + (f", {changed} flown other than the expert's label" if changed else "")
        + ")"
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
        command = command_line(args)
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


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """This group's subcommands."""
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
    col.add_argument("--size", type=size_arg, default=(64, 80), help="camera HxW (default 64x80)")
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
    col.add_argument(
        "--map", action="store_true",
        help="also store the privileged map observation (for the privileged-map backbone)",
    )
    col.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    col.set_defaults(func=_cmd_data_collect)
    dm = data.add_parser("demos", help="expert demonstrations as a LeRobot dataset")
    dm.add_argument("--expert", default="privileged", choices=("privileged",))
    dm.add_argument("--family", required=True, help="family name or a family YAML file")
    dm.add_argument("--episodes", type=int, required=True)
    dm.add_argument("--seed", type=int, default=0)
    dm.add_argument("--task", default="route", choices=("route", "roam"))
    dm.add_argument("--split", default="train", choices=("train", "val", "test"))
    dm.add_argument("--images", default="rgb", help="rgb plus optionally depth,normal,map")
    dm.add_argument("--size", type=size_arg, default=(64, 80), help="camera HxW (default 64x80)")
    dm.add_argument("--out", required=True, help="dataset root (a rerun resumes)")
    dm.set_defaults(func=_cmd_data_demos)
    st = data.add_parser("stats", help="label distribution table and bar chart")
    st.add_argument("dataset")
    st.add_argument("--out", default=None, help="PNG (default DATASET/label_distribution.png)")
    st.set_defaults(func=_cmd_data_stats)
    ver = data.add_parser(
        "verify",
        help="check a dataset's shards (or a demo dataset's files) against the digests written "
        "when it was made",
    )
    ver.add_argument("dataset")
    ver.set_defaults(func=_cmd_data_verify)
    show = data.add_parser(
        "show",
        help="one demo episode as a picture: the flight on its map, the goal, the expert's "
        "and the flown primitives, camera frames",
    )
    show.add_argument("dataset", help="a demo dataset (rlnav data demos)")
    show.add_argument("--episode", type=int, default=0)
    show.add_argument("--out", default=None, help="PNG (default DATASET/episode_N.png)")
    show.set_defaults(func=_cmd_data_show)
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
        formatter_class=DefaultsHelp,
    )
    imp.add_argument(
        "kind",
        choices=("nyu", "folder", "7scenes"),
        help="nyu: nyu_depth_v2_labeled.mat; folder: DIR/rgb (or image) + DIR/depth, paired by "
        "name or TUM timestamp; 7scenes: frame-N.color.png + frame-N.depth.png",
    )
    imp.add_argument("source", help="the .mat file or the folder")
    imp.add_argument("--out", required=True, help="dataset folder to write")
    imp.add_argument("--size", type=size_arg, default="64x80", help="HxW of the dataset")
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

