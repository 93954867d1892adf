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
    rlnav suite SUITE.yaml [--executor local|ray] [--workers N] [--dry-run]
    rlnav leaderboard RESULTS [--family F] [--metric M]
    rlnav report RESULTS                   one self-contained HTML file of a suite

User errors (bad names, files, keys, values) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from pathlib import Path

from rich.console import Console

from rlnav.cli import bench, data, env, evaluate, suite, train
from rlnav.cli.common import EXIT_INTERRUPTED, EXIT_USER_ERROR, FAST_HELP, mark_subcommands
from rlnav.world.config import ConfigError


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

    for group in (train, evaluate, env, bench, data, suite):
        group.add_parsers(sub)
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

    mark_subcommands(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: run a subcommand; user errors exit 2 with one line, no traceback."""
    from rlnav.core.process_env import apply_reproducible_env, keep_freed_memory

    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)  # cleanup handlers run, as on Ctrl-C
    keep_freed_memory()
    if args.command not in ("bench",) and not getattr(args, "fast", False):
        # Before anything imports torch: ATen's and MKL's kernels are fixed per process.
        apply_reproducible_env()
    from rlnav.core.files import disk_full, hold_output, sweep_temporaries
    from rlnav.data.format import DatasetError
    from rlnav.runs.schema import RunError
    from rlnav.sim.env import InvalidActionError
    from rlnav.suite import SuiteError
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
    except SuiteError as exc:  # a unit failed: its log says why; the finished ones are kept
        print(f"rlnav: error: {exc}", file=sys.stderr)
        return 1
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

