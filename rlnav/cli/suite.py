"""``rlnav suite``, ``rlnav leaderboard`` and ``rlnav report``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

if TYPE_CHECKING:
    from rlnav.suite.plan import Plan


def _results_of(args: argparse.Namespace) -> Path:
    return Path(args.out) if args.out else Path(args.suite).parent


def _cmd_suite(args: argparse.Namespace, console: Console) -> int:
    from rlnav.suite.execute import default_workers, run_suite
    from rlnav.suite.plan import resolve
    from rlnav.suite.spec import load_suite, replace_protocol

    spec = load_suite(Path(args.suite))
    if args.episodes is not None:
        spec = replace_protocol(spec, episodes=args.episodes)
    work = Path(args.work) if args.work else Path("runs/suites")  # shared: a unit is one folder
    plan = resolve(spec, work)
    if args.dry_run:
        workers = args.workers or default_workers(spec.threads)
        print_plan(plan, workers, console, _results_of(args))
        return 0
    from rlnav.core.files import hold_output

    results = _results_of(args)
    with hold_output(results / "episodes"):  # one suite writes a results folder at a time
        run_suite(plan, results, args.executor, args.workers, args.address, console)
    return 0


def print_plan(plan: Plan, workers: int, console: Console, results: Path | None = None) -> None:
    """The units, whether each is finished, and an estimate of the time left (a unit's
    measured time where a previous run recorded it, else a rough model's)."""
    from rlnav.suite.estimate import episode_s, estimate_s, makespan_s, measured_s

    measured = measured_s(plan.spec, results)
    table = Table(title=f"suite {plan.spec.name}: {len(plan.units)} units")
    for col in ("kind", "unit", "folder", "state", "estimate"):
        table.add_column(col)
    cost: dict[Path, float] = {}
    finished: list[Path] = []
    for unit in plan.units:
        done = unit.finished()
        if done:
            finished.append(unit.folder)
        else:
            cost[unit.folder] = estimate_s(unit, measured)
        timed = " (measured)" if unit.folder.name in measured else ""
        table.add_row(
            unit.kind,
            unit.label,
            str(unit.folder),
            "finished" if done else "to run",
            "-" if done else f"{cost[unit.folder] / 60:.1f} min{timed}",
        )
    console.print(table)
    n_timed = sum(1 for u in plan.units if u.folder in cost and u.folder.name in measured)
    p = plan.spec.protocol
    n_policies = len(plan.spec.references) + len(plan.flown)
    per_policy = len(p.families) * p.episodes
    episodes = n_policies * per_policy
    flying_s = per_policy * (
        len(plan.spec.references) * episode_s(None) + sum(episode_s(u) for u in plan.flown)
    )
    units_min = makespan_s(plan.units, cost, max(1, workers), finished) / 60
    console.print(
        f"evaluation: {n_policies} policies x {len(p.families)} families x {p.episodes} "
        f"{p.split} episodes ({p.task}); with {workers} worker(s) the units left take about "
        f"{units_min:.0f} min ({n_timed} of {len(cost)} timed by a previous run's units.json, "
        f"the others by a rough model of a 2-core machine) and {episodes:,} episodes about "
        f"{flying_s / 60 / max(1, workers):.0f} min, less what the store holds"
    )


def _cmd_leaderboard(args: argparse.Namespace, console: Console) -> int:
    from rlnav.suite.leaderboard import print_leaderboard, read_plan, write_leaderboard
    from rlnav.suite.store import EpisodeStore

    results = Path(args.results)
    record = read_plan(results)
    rows = write_leaderboard(
        results, record, EpisodeStore(results / "episodes"), args.metric, args.family, args.task
    )
    print_leaderboard(rows, console)
    console.print(f"wrote {results}/leaderboard.md, .csv, .json")
    return 0


def _cmd_report(args: argparse.Namespace, console: Console) -> int:
    from rlnav.suite.report import write_report

    console.print(f"wrote {write_report(Path(args.results))}")
    return 0


def _cmd_crashes(args: argparse.Namespace, console: Console) -> int:
    from rlnav.suite.crashes import write_crashes
    from rlnav.suite.leaderboard import read_plan
    from rlnav.suite.report import write_report
    from rlnav.suite.store import EpisodeStore

    results = Path(args.results)
    out = write_crashes(read_plan(results), EpisodeStore(results / "episodes"), results)
    console.print(f"wrote {out}/ and {write_report(results)}" if out else "no run collided")
    return 0


def _cmd_flight(args: argparse.Namespace, console: Console) -> int:
    from rlnav.eval.flight import flight_rows, flights_figure, write_flight_table
    from rlnav.suite.leaderboard import read_plan, suite_episodes
    from rlnav.suite.store import EpisodeStore
    from rlnav.world.config import ConfigError, load_family
    from rlnav.world.families import generate_world

    results = Path(args.results)
    record = read_plan(results)
    if record["protocol"]["task"] != "roam":
        raise ConfigError(
            f"{results}: its suite flew the {record['protocol']['task']} task; the flight table "
            "is of roam flights (evaluate: {task: roam, families: [building]})"
        )
    episodes = suite_episodes(record, EpisodeStore(results / "episodes"))
    worlds = {
        (family, seed): generate_world(load_family(family), seed)
        for family, seed in sorted({(e.family, e.world_seed) for e in episodes})
    }
    rows = flight_rows(episodes, worlds)
    paths = write_flight_table(results, rows)
    paths.append(flights_figure(episodes, worlds, results / "flights.png"))
    console.print(paths[0].read_text())
    console.print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``suite`` and ``leaderboard``."""
    su = sub.add_parser("suite", help="build, train and evaluate a suite; skips what is done")
    su.add_argument("suite", help="the suite file (results/<suite>/suite.yaml)")
    su.add_argument("--executor", choices=("local", "ray"), default="local")
    su.add_argument(
        "--workers",
        type=int,
        default=None,
        help="units at once (default: cores // the suite's threads)",
    )
    su.add_argument("--address", default=None, help="Ray's address (default: a local instance)")
    su.add_argument("--work", default=None, help="where units go (default runs/suites, shared)")
    su.add_argument("--out", default=None, help="results folder (default: the suite file's)")
    su.add_argument(
        "--episodes", type=int, default=None, help="test episodes per family instead of the suite's"
    )
    su.add_argument("--dry-run", action="store_true", help="print the plan and an estimate")
    su.set_defaults(func=_cmd_suite)
    lb = sub.add_parser("leaderboard", help="a suite's ranked policies from its episode store")
    lb.add_argument("results", help="a suite's results folder")
    lb.add_argument("--family", default=None)
    lb.add_argument("--task", default=None)
    lb.add_argument("--metric", default="success")
    lb.set_defaults(func=_cmd_leaderboard)
    rp = sub.add_parser("report", help="a suite's results as one self-contained HTML file")
    rp.add_argument("results", help="a suite's results folder")
    rp.set_defaults(func=_cmd_report)
    cr = sub.add_parser(
        "crashes",
        help="the frames before a collision of each algo's best run (flown again), into the "
        "suite's report",
    )
    cr.add_argument("results", help="a suite's results folder (its runs' folders must exist)")
    cr.set_defaults(func=_cmd_crashes)
    fl = sub.add_parser(
        "flight", help="a roam suite's flight table (the paper's flight test) and its figure"
    )
    fl.add_argument("results", help="the results folder of a suite that flew the roam task")
    fl.set_defaults(func=_cmd_flight)
