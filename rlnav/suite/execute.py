"""``rlnav suite``: build, train and evaluate a suite's units, skipping what is finished.

Units run as their own processes (:mod:`rlnav.cli.child`), each one ``rlnav`` command with
``--resume``, so a suite killed at any moment and started again continues every unfinished
unit where it stopped and never repeats a finished one. Two executors run the same commands:

- ``local``: ``workers`` at once on this machine (default: CPU cores // the suite's
  ``threads``; more than the cores hold oversubscribes them and runs several times slower);
- ``ray``: each unit a Ray task with ``num_cpus`` = its threads, on the instance
  ``ray.init(address=...)`` reaches (a local one when no address is given). On a cluster the
  work folder and the results folder must be on storage every node sees at the same path
  (NFS, a mounted bucket): units read the folders of the units before them.

Then every policy (the finished runs and the reference policies) flies the protocol's
episodes that the episode store (:mod:`rlnav.suite.store`) lacks, ten at a time, in the
executor's workers (``local``: a pool of spawned processes; ``ray``: Ray tasks of one CPU, each
worker process loading the policies once), and the leaderboard is written from the store.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from rich.console import Console

from rlnav.core.files import atomic_write
from rlnav.eval.closed_loop import EvalSpec
from rlnav.suite import SuiteError
from rlnav.suite.estimate import (
    UNITS_FILE,
    estimate_s,
    longest_first,
    makespan_s,
    measured_s,
)
from rlnav.suite.plan import Plan, Unit
from rlnav.suite.store import EpisodeStore, missing_runs, policy_id, spec_id
from rlnav.world.config import ConfigError

EVAL_CHUNK = 10  # episodes per store file (and per task handed to an evaluation worker)
PLAN_FILE = "plan.json"  # in the results folder: the policies and specs the leaderboard reads


def unit_log(plan: Plan, unit: Unit) -> Path:
    """Where a unit's output goes (beside the work folder's units)."""
    return plan.work / "logs" / f"{unit.folder.name}.log"


def run_unit(
    argv: Sequence[str],
    log: str,
    threads: int,
    children: set[subprocess.Popen[bytes]] | None = None,
) -> int:
    """One unit's command as a child process (output appended to ``log``); its exit status.
    The child is in ``children`` while it runs (for the executor to stop it)."""
    env = {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "OMP_NUM_THREADS": str(threads),
        "MKL_NUM_THREADS": str(threads),
    }
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        out.write(f"$ rlnav {' '.join(argv)}\n".encode())
        out.flush()
        child = subprocess.Popen(
            [sys.executable, "-m", "rlnav.cli.child", *argv],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
        if children is not None:
            children.add(child)
        try:
            return child.wait()
        finally:
            if children is not None:
                children.discard(child)


class LocalExecutor:
    """``workers`` units at once, each its own process (threads only wait on them)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool = ThreadPoolExecutor(workers)
        self.children: set[subprocess.Popen[bytes]] = set()

    def submit(self, argv: Sequence[str], log: Path, threads: int) -> Future[int]:
        return self.pool.submit(run_unit, list(argv), str(log), threads, self.children)

    def close(self, interrupted: bool = False) -> None:
        """Wait for the running units; ``interrupted``: first send each one ``SIGTERM`` (it
        stops as on Ctrl-C, and its ``--resume`` continues it), instead of waiting for every
        running training to finish."""
        if interrupted:
            for child in list(self.children):
                child.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """Each unit a Ray task (``num_cpus`` its torch threads) on the instance at ``address``
    (a new local one when None, with ``workers`` x threads CPUs)."""

    def __init__(self, workers: int, threads: int, address: str | None) -> None:
        # A local instance's workers run in this environment already. Ray's uv hook (on when
        # the driver runs under `uv run`, as the README's commands do) packed the working
        # folder and started every worker through uv again: the Ray test took 68 s instead of
        # 22. Ray reads the switch when imported, so it is also set if it was.
        no_uv_hook = not address and (
            os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0") == "0"
        )
        try:
            import ray
        except ImportError:
            raise ConfigError("--executor ray: Ray is not installed (pip install ray)") from None
        if no_uv_hook:
            from ray._private import ray_constants

            ray_constants.RAY_ENABLE_UV_RUN_RUNTIME_ENV = False
        self.ray = ray
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                # Ray starts its task workers at niceness 15: beside any other busy process
                # they starved (a suite's evaluation on Ray ran at 1% of a core beside two
                # trainings). A local instance's units are the user's foreground work.
                os.environ.setdefault("RAY_worker_niceness", "0")
                ray.init(num_cpus=workers * threads, include_dashboard=False, log_to_driver=False)
        self.remote = ray.remote(run_unit)
        self.evaluate = ray.remote(num_cpus=1)(eval_chunk)
        self.workers = workers
        self.refs: list[Any] = []

    def submit(self, argv: Sequence[str], log: Path, threads: int) -> Future[int]:
        ref = self.remote.options(num_cpus=threads).remote(list(argv), str(log), threads)
        self.refs.append(ref)
        return ref.future()

    def close(self, interrupted: bool = False) -> None:
        """The instance is the caller's (a local one ends with the process); ``interrupted``:
        cancel the units still running (their children die with their Ray workers)."""
        if interrupted:
            for ref in self.refs:
                self.ray.cancel(ref, force=True)


def eval_chunk(targets: list[str], index: int, spec: EvalSpec, episodes: list[int]) -> Any:
    """One evaluation task on a Ray worker: ``episodes`` of ``spec`` by the ``index``-th of
    ``targets``; the worker process loads the policies once (one torch thread, reproducible
    mode) and keeps them, with its envs, for the next task of the same targets."""
    from rlnav.eval import run as worker

    if worker._WORKER.get("targets") != targets:
        worker._init_worker(targets, True)
        worker._WORKER["targets"] = list(targets)
    return worker._run_chunk(index, spec, episodes)


def default_workers(threads: int) -> int:
    """Units at once so that workers x threads fits the machine's cores."""
    return max(1, (os.cpu_count() or 1) // max(1, threads))


def build_units(plan: Plan, executor: Any, threads: int, console: Console, results: Path) -> None:
    """Run every unfinished unit once the units it reads are finished, the longest ready unit
    first by :mod:`rlnav.suite.estimate` (so that a long unit does not start last and run
    alone at the end)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    todo = [u for u in plan.units if not u.finished()]
    finished = {u.folder for u in plan.units if u not in todo}
    if not todo:
        console.print(f"{len(plan.units)} units: all finished")
        return
    console.print(f"{len(plan.units)} units: {len(finished)} finished, {len(todo)} to run")
    measured = measured_s(plan.spec, results)
    cost = {u.folder: estimate_s(u, measured) for u in todo}
    running: dict[Future[int], tuple[Unit, float, bool]] = {}
    failed: list[str] = []
    columns = (
        TextColumn("[bold]units"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[running]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("units", total=len(todo), running="")
        while todo or running:
            blocked = {u.folder for u in todo} | {u.folder for u, _, _ in running.values()}
            ready = [u for u in todo if not any(n in blocked or n not in finished for n in u.needs)]
            for unit in longest_first(ready, cost)[: max(0, executor.workers - len(running))]:
                todo.remove(unit)
                resumed = unit.folder.exists()  # a killed attempt's partial folder
                running[executor.submit(unit.argv, unit_log(plan, unit), threads)] = (
                    unit,
                    time.monotonic(),
                    resumed,
                )
            if not running:  # what is left waits on a unit that failed
                failed += [f"{u.label}: not run (a unit it reads failed)" for u in todo]
                break
            bar.update(
                task, running="running: " + ", ".join(u.label for u, _, _ in running.values())
            )
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for future in done:
                unit, t0, resumed = running.pop(future)
                code = future.result()
                took = time.monotonic() - t0
                record_time(results, unit, took, code, resumed)
                if code == 0 and unit.finished():
                    finished.add(unit.folder)
                    now = time.monotonic()
                    busy = {
                        u.folder: max(0.0, cost[u.folder] - (now - t))
                        for u, t, _ in running.values()
                    }
                    left = makespan_s(todo, cost, executor.workers, finished, busy)
                    more = (
                        f"; {len(todo) + len(busy)} left, about {left / 60:.1f} min"
                        if (todo or busy)
                        else ""
                    )
                    bar.console.print(
                        f"done {unit.label} ({took / 60:.1f} min) -> {unit.folder}{more}"
                    )
                else:
                    failed.append(f"{unit.label}: exit {code}, see {unit_log(plan, unit)}")
                bar.advance(task)
    if failed:
        raise SuiteError(f"{len(failed)} unit(s) failed: " + "; ".join(failed))


SUITE_PACKAGES = ("lerobot", "sb3-contrib", "ray", "scipy", "pyarrow", "opencv-python-headless")


def record_time(results: Path, unit: Unit, seconds: float, code: int, resumed: bool) -> None:
    """Add one attempt's wall time to the unit's entry in ``units.json`` (beside plan.json).

    An attempt that started from nothing (``resumed`` false: the unit's folder did not exist)
    starts the entry again: what it held was another making of the unit (a committed
    ``units.json`` read by a run from a clean checkout, say), not an earlier attempt of this
    one, and summing the two would report time this run never spent.
    """
    path = results / UNITS_FILE
    try:
        units = json.loads(path.read_text()) if path.is_file() else {}
    except ValueError:
        units = {}
    if not resumed:
        units.pop(unit.folder.name, None)
    entry = units.setdefault(
        unit.folder.name, {"label": unit.label, "kind": unit.kind, "seconds": 0.0, "attempts": 0}
    )
    entry["seconds"] = round(float(entry.get("seconds", 0.0)) + seconds, 1)
    entry["attempts"] = int(entry.get("attempts", 0)) + 1
    entry["exit"] = code
    atomic_write(path, json.dumps(units, indent=2, sort_keys=True).encode())


def protocol_specs(plan: Plan) -> list[EvalSpec]:
    """The protocol's episodes, one spec per family."""
    p = plan.spec.protocol
    return [EvalSpec(f, p.task, p.split, p.episodes, p.seed) for f in p.families]


def targets(plan: Plan) -> list[str]:
    """What the suite evaluates: its reference policies, then what its runs' flights load
    (a run folder, or the checkpoint of it that ``fly`` names)."""
    return [*plan.spec.references, *(str(u.weights) for u in plan.flown)]


def evaluate_missing(
    plan: Plan, store: EpisodeStore, workers: int, console: Console, ray_executor: Any = None
) -> tuple[int, int, dict[str, Any]]:
    """Fly every episode of the protocol that the store lacks, for every policy (on Ray when
    ``ray_executor`` is given); returns (episodes flown, episodes already stored, the plan
    record the leaderboard reads)."""
    from rlnav.eval.identity import keyed
    from rlnav.eval.run import progress_bar, resolve

    names = targets(plan)
    units = {str(u.weights): u for u in plan.flown}
    # a run's rows pool seeds by the suite's recipe identity, which (unlike the run record's
    # recipe hash) does not hold the work folder's path; its tag is the suite's name for it
    loaded = [resolve(t) for t in names]
    keys = keyed(
        names,
        [
            replace(k, recipe=units[t].recipe, tag=units[t].tag) if t in units else k
            for t, (k, _) in zip(names, loaded, strict=True)
        ],
    )
    resolved = [(k, p) for k, (_, p) in zip(keys, loaded, strict=True)]
    specs = protocol_specs(plan)
    sids = {s.family: spec_id(s) for s in specs}
    policies, jobs = [], []
    stored = taken = 0
    # the included suites' stores, where they ran into their own folders (the default)
    others = [EpisodeStore(p.parent / "episodes") for p in plan.spec.includes]
    for i, (target, key) in enumerate(zip(names, keys, strict=True)):
        unit = units.get(target)
        pid = policy_id(key, unit.folder, unit.weights) if unit else policy_id(key, None)
        # "target": the run folder (its record, curves and times); "weights": what is flown
        policies.append(
            {
                "target": str(unit.folder) if unit else target,
                "weights": target,
                "policy_id": pid,
                "label": key.label,
                "key": asdict(key),
            }
        )
        for s in specs:
            for other in others:
                taken += store.take_from(other, pid, sids[s.family], s.episodes)
            have = store.flown(pid, sids[s.family])
            stored += len(have & set(range(s.episodes)))
            for block in missing_runs(have, s.episodes):
                jobs += [
                    (i, s, pid, block[j : j + EVAL_CHUNK]) for j in range(0, len(block), EVAL_CHUNK)
                ]
    record = {
        "suite": plan.spec.name,
        "protocol": asdict(plan.spec.protocol),
        "specs": sids,
        "policies": policies,
        "compare": [{"name": n, "a": a, "b": b} for n, a, b in plan.spec.comparisons],
    }
    total = sum(len(j[3]) for j in jobs)
    if taken:
        console.print(f"took {taken} episodes from the included suites' stores")
    if not jobs:
        return 0, stored, record
    console.print(f"closed loop: {total} episodes to fly, {stored} already in the store")
    with progress_bar(console) as bar:
        task = bar.add_task("closed loop", total=total, rate="")
        flights = (
            _fly_ray(names, jobs, ray_executor)
            if ray_executor is not None
            else _fly(names, resolved, jobs, workers)
        )
        try:
            for i, spec, pid, records in flights:
                label, recipe = keys[i].label, keys[i].recipe
                store.add(
                    pid,
                    sids[spec.family],
                    [replace(r, policy=label, recipe=recipe) for r in records],
                )
                bar.advance(task, len(records))
                speed = bar.tasks[0].speed
                bar.update(task, rate=f"{speed:.1f} episodes/s" if speed else "")
        finally:
            flights.close()  # interrupted: its workers stop now, not when it is collected
    return total, stored, record


def _fly(names: list[str], resolved: list[Any], jobs: list[Any], workers: int) -> Any:
    """(policy index, spec, policy id, records) per job, in one process or ``workers``."""
    from rlnav.core.torch_setup import torch_settings
    from rlnav.eval.closed_loop import env_for, evaluate_episodes

    if workers <= 1:
        envs: dict[Any, Any] = {}
        with torch_settings(1, deterministic=True, reproducible=True):
            for i, spec, pid, episodes in jobs:
                key, policy = resolved[i]
                env = envs.get((i, spec))
                if env is None:
                    env = envs[(i, spec)] = env_for(policy, spec)
                yield i, spec, pid, evaluate_episodes(policy, key, spec, episodes, env)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from rlnav.core.process_env import stopped_on_exit
    from rlnav.eval.run import _init_worker, _run_chunk

    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, context, initializer=_init_worker, initargs=(names, True))
    with stopped_on_exit(pool):
        futures = {
            pool.submit(_run_chunk, i, spec, episodes): (i, spec, pid)
            for i, spec, pid, episodes in jobs
        }
        for future in as_completed(futures):
            i, spec, pid = futures[future]
            yield i, spec, pid, future.result()


def _fly_ray(names: list[str], jobs: list[Any], executor: RayExecutor) -> Any:
    """(policy index, spec, policy id, records) per job, each a Ray task, as they finish."""
    ray = executor.ray
    refs = {
        executor.evaluate.remote(names, i, spec, episodes): (i, spec, pid)
        for i, spec, pid, episodes in jobs
    }
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            i, spec, pid = refs[done[0]]
            yield i, spec, pid, ray.get(done[0])
    finally:  # interrupted (see evaluate_missing): the tasks not yet run are not wanted
        for ref in pending:
            ray.cancel(ref, force=True)


def run_suite(
    plan: Plan,
    results: Path,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    console: Console | None = None,
    write: Callable[[Path, dict[str, Any], EpisodeStore], Any] | None = None,
) -> dict[str, Any]:
    """Build every unit, evaluate what the store lacks, write the plan record and the
    leaderboard into ``results``; returns counts and times."""
    from rlnav.suite.leaderboard import write_leaderboard

    console = console or Console()
    threads = plan.spec.threads
    workers = workers or default_workers(threads)
    if workers * threads > (os.cpu_count() or 1):
        console.print(
            f"[yellow]{workers} workers x {threads} threads > "
            f"{os.cpu_count()} cores: the units will take turns and run slower"
        )
    t0 = time.monotonic()
    ex: Any = (
        RayExecutor(workers, threads, address) if executor == "ray" else LocalExecutor(workers)
    )
    try:
        build_units(plan, ex, threads, console, results)
        t_build = time.monotonic() - t0
        from rlnav.suite.offline import write_offline

        offline = write_offline(plan, results)
        if offline is not None:
            console.print(f"offline table of {len(plan.offline)} evaluations in {offline}/")
        store = EpisodeStore(results / "episodes")
        flown, stored, record = evaluate_missing(
            plan, store, workers, console, ex if executor == "ray" else None
        )
    except BaseException:  # Ctrl-C, SIGTERM, a failed unit: stop what runs, do not wait on it
        ex.close(interrupted=True)
        raise
    ex.close()
    t_eval = time.monotonic() - t0 - t_build
    from rlnav.runs.schema import git_commit, versions

    record["command"] = f"rlnav suite {plan.spec.path}"
    record["git_commit"] = git_commit()
    record["versions"] = versions(SUITE_PACKAGES)
    atomic_write(results / PLAN_FILE, json.dumps(record, indent=2).encode())
    (write or write_leaderboard)(results, record, store)
    from rlnav.suite.crashes import write_crashes
    from rlnav.suite.report import write_report

    write_crashes(record, store, results)

    report = write_report(results)
    summary = {
        "units": len(plan.units),
        "episodes_flown": flown,
        "episodes_stored": stored,
        "build_s": round(t_build, 1),
        "evaluated_on": executor,
        "evaluate_s": round(t_eval, 1),
    }
    console.print(
        f"flew {flown} episodes ({stored} already in the store); units "
        f"{t_build:.0f} s, closed loop {t_eval:.0f} s; leaderboard and {report} in {results}/"
    )
    return summary
