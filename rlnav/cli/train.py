"""``rlnav train`` (any registered algo) and ``rlnav select-checkpoint``."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console

from rlnav.algos.registry import known_algos
from rlnav.cli.common import FAST_HELP, yaml_value
from rlnav.world.config import ConfigError


def train_overrides(args: argparse.Namespace) -> dict[str, object]:
    """The recipe settings ``rlnav train``'s arguments override: ``--set KEY=VALUE`` (values
    read as YAML), ``--fast`` (reproducible false), ``--frames`` and ``--fusion``."""
    bad = [kv for kv in args.set if "=" not in kv]
    if bad:
        raise ConfigError(f"--set {bad[0]}: expected KEY=VALUE, e.g. --set epochs=3")
    parsed = {k: yaml_value(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    if args.fast:
        parsed["reproducible"] = False
    for key in ("frames", "fusion"):  # shortcuts of --set
        if getattr(args, key) is not None:
            parsed[key] = getattr(args, key)
    return parsed


def _cmd_train(args: argparse.Namespace, console: Console) -> int:
    from rlnav.perception.registry import get_backbone

    try:
        get_backbone(args.backbone)  # before any data is collected
    except KeyError as exc:  # unknown backbone: the message lists the known ones
        raise ConfigError(str(exc.args[0])) from None
    from rlnav.algos.registry import get_algo

    algo = get_algo(args.algo)
    cfg = algo.load_config(Path(args.recipe) if args.recipe else None, train_overrides(args))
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


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """This group's subcommands."""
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

    sel = sub.add_parser(
        "select-checkpoint",
        help="rlnav's closed-loop model selection over a lerobot-train run's checkpoints",
    )
    sel.add_argument("output_dir", help="lerobot-train's --output_dir (an rlnav_bc run)")
    sel.add_argument("--episodes", type=int, default=10, help="validation episodes (BC's default)")
    sel.add_argument("--fast", action="store_true", help="CPU-dependent kernels (faster)")
    sel.set_defaults(func=_cmd_select_checkpoint)


