"""``rlnav eval``, ``eval-offline``, ``curves`` and ``paper-table``."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rlnav.cli.common import FAST_HELP, DefaultsHelp, command_line
from rlnav.world.config import ConfigError, load_family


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
    command = command_line(args, family=families)  # the families flown, defaulted or not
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


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """This group's subcommands."""
    cl = sub.add_parser(
        "eval",
        help="closed loop: runs and reference policies on the same held-out episodes",
        formatter_class=DefaultsHelp,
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


