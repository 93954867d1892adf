"""``rlnav eval``: fly runs and reference policies on the same held-out episodes and write
``episodes.jsonl`` (one line per episode), ``summary.json`` / ``summary.md`` (95% intervals),
``trajectories.png``, ``success.png`` (every policy's success and route progress with its
interval) and, with ``--video``, an MP4 of the first episode."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table

from rlnav.agents import REFERENCE_NAMES, Policy, reference_policy
from rlnav.core.files import atomic_write
from rlnav.core.process_env import die_with_parent, skip_collections_at_exit, stopped_on_exit
from rlnav.core.torch_setup import torch_settings
from rlnav.eval.closed_loop import (
    EpisodeRecord,
    EvalSpec,
    PolicyKey,
    env_for,
    evaluate_episodes,
    evaluate_policy,
    run_episode,
)
from rlnav.eval.figures import interval_plot, trajectories_figure, write_mp4
from rlnav.eval.identity import keyed, recipe_hash
from rlnav.eval.summary import cell, markdown_table, summarise
from rlnav.sim.viz import finite_json


def resolve(target: str) -> tuple[PolicyKey, Policy]:
    """A reference policy's name or a run folder -> (its key, the policy)."""
    if target in REFERENCE_NAMES:
        return PolicyKey(target), reference_policy(target)
    from rlnav.algos.registry import checkpoint_algo
    from rlnav.runs import load_policy, read_record

    policy = load_policy(target)  # checks the whole run before its record is read for the key
    inside = run_checkpoint(Path(target))
    if inside is not None:  # a checkpoint of an rlnav run: the run's key, tagged by the step
        record, tag = inside
        return replace(run_key(record), tag=tag), policy
    bare = checkpoint_algo(Path(target))
    if bare is not None:  # e.g. a lerobot-train checkpoint: no rlnav record
        return bare.checkpoint_key(Path(target), policy), policy
    return run_key(read_record(Path(target))), policy


def run_checkpoint(target: Path) -> tuple[dict[str, Any], str] | None:
    """(the run's record, a tag: ``last`` or ``step N``) when ``target`` is a checkpoint a
    finished rlnav run keeps (``RUN/checkpoints/NAME/pretrained_model``, as BC's are), else
    None (a bare ``lerobot-train`` checkpoint has no rlnav record beside it)."""
    from rlnav.runs.schema import RunError, read_record

    if target.name != "pretrained_model" or target.parent.parent.name != "checkpoints":
        return None
    run = target.parent.parent.parent
    if not (run / "config.json").is_file():
        return None
    try:
        record = read_record(run)
    except RunError:
        return None
    name = target.parent.name
    return record, ("last" if name == "last" else f"step {int(name)}" if name.isdigit() else name)


def run_key(record: dict) -> PolicyKey:
    """A run folder's row key: its algo's label (``row_algo``: ``+goal``, ``+dagger``), backbone
    and mode, fusion and window, seed and the hash of its recipe without the seed."""
    from rlnav.algos.registry import get_algo

    mode = record["recipe"].get("backbone_mode", "scratch")
    backbone = record["backbone"] + (f"/{mode}" if mode != "scratch" else "")
    plugin = get_algo(record["algo"])
    algo = plugin.row_algo(record)
    fusion, frames = str(record.get("fusion", "none")), int(record.get("frames", 1))
    fusion += f"/{frames}" if frames > 1 else ""  # keyed by fusion and window length
    if hasattr(plugin, "row_fusion"):  # an algo whose model over time is not a window fusion
        fusion = plugin.row_fusion(record)
    return PolicyKey(algo, backbone, fusion, int(record["seed"]), recipe_hash(record))


def resolve_all(targets: Sequence[str]) -> list[tuple[PolicyKey, Policy]]:
    """Every target resolved (:func:`resolve`), keyed for one table
    (:func:`rlnav.eval.identity.keyed`: the same policy twice is refused)."""
    resolved = [resolve(t) for t in targets]
    keys = keyed(targets, [k for k, _ in resolved])
    return [(k, p) for k, (_, p) in zip(keys, resolved, strict=True)]


def progress_bar(console: Console) -> Progress:
    """The bar every closed-loop loop shows: done / total, episodes/s, elapsed."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        console=console,
    )


def _advance(bar: Progress, task: TaskID, episodes: int) -> None:
    """Advance the closed-loop bar by ``episodes`` and show the rate."""
    bar.advance(task, episodes)
    speed = bar.tasks[0].speed
    bar.update(task, rate=f"{speed:.1f} episodes/s" if speed else "")


def evaluate_targets(
    policies: Sequence[tuple[PolicyKey, Policy]],
    specs: Sequence[EvalSpec],
    console: Console,
    reproducible: bool = True,
) -> list[EpisodeRecord]:
    """Every policy on every spec, with a progress bar; torch runs one thread, deterministic
    kernels (one flipped argmax changes a whole trajectory)."""
    total = sum(s.episodes for s in specs) * len(policies)
    out: list[EpisodeRecord] = []
    with torch_settings(1, deterministic=True, reproducible=reproducible), progress_bar(
        console
    ) as bar:
        task = bar.add_task("closed loop", total=total, rate="")

        def tick() -> None:
            _advance(bar, task, 1)

        for spec in specs:
            for key, policy in policies:
                out += evaluate_policy(policy, key, spec, progress=tick)
    return out


CHUNK_EPISODES = 4  # episodes per task handed to a worker (one env per policy and family)
_WORKER: dict[str, Any] = {}  # a worker process's policies and envs


def _init_worker(targets: Sequence[str], reproducible: bool) -> None:
    die_with_parent()
    skip_collections_at_exit()  # the pool's shutdown waits for its workers to end
    settings = torch_settings(1, deterministic=True, reproducible=reproducible)
    settings.__enter__()  # for the worker's whole life
    cv2.setNumThreads(1)  # the envs' OpenCV too: one thread per worker
    _WORKER["policies"] = resolve_all(targets)
    _WORKER["envs"] = {}


def _run_chunk(index: int, spec: EvalSpec, episodes: list[int]) -> list[EpisodeRecord]:
    key, policy = _WORKER["policies"][index]
    env = _WORKER["envs"].get((index, spec))
    if env is None:
        env = _WORKER["envs"][(index, spec)] = env_for(policy, spec)
    return evaluate_episodes(policy, key, spec, episodes, env)


def evaluate_in_workers(
    targets: Sequence[str],
    specs: Sequence[EvalSpec],
    console: Console,
    workers: int,
    reproducible: bool = True,
) -> list[EpisodeRecord]:
    """:func:`evaluate_targets` for ``targets`` (run folders or reference names) spread over
    ``workers`` processes, each with its own envs, its copy of every policy and one torch
    thread. Episodes are handed out a few at a time; the records come back in the order one
    process gives, with the same numbers (only the measured latencies differ)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    jobs = [
        (si, pi, list(range(start, min(start + CHUNK_EPISODES, spec.episodes))))
        for si, spec in enumerate(specs)
        for pi in range(len(targets))
        for start in range(0, spec.episodes, CHUNK_EPISODES)
    ]
    done: dict[tuple[int, int, int], list[EpisodeRecord]] = {}
    total = sum(s.episodes for s in specs) * len(targets)
    # spawn, not fork: a forked child of a process that has started torch's threads can hang
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        workers, context, initializer=_init_worker, initargs=(list(targets), reproducible)
    )
    with stopped_on_exit(pool), progress_bar(console) as bar:
        task = bar.add_task(f"closed loop ({workers} workers)", total=total, rate="")
        futures = {
            pool.submit(_run_chunk, pi, specs[si], episodes): (si, pi, episodes[0])
            for si, pi, episodes in jobs
        }
        for future in as_completed(futures):
            records = future.result()
            done[futures[future]] = records
            _advance(bar, task, len(records))
    return [r for key in sorted(done) for r in done[key]]


CAPTION_PX = 24  # the bar above each video frame: the policy, the step, then the outcome
OUTCOME_FRAMES = 4  # the last frame held this long (1 s at 4 frames/s) with the outcome


def _captioned(frame: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((CAPTION_PX, frame.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (6, CAPTION_PX - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.concatenate([bar, frame])


def record_video(policy: Policy, spec: EvalSpec, path: Path, label: str = "") -> Path:
    """Episode 0 of ``spec``: the camera's view beside the top view, one frame per step, under
    a bar naming ``label`` and the step, the last frame held with the episode's outcome."""
    env = env_for(policy, spec, render_size=(240, 640), render_view="both")
    frames: list[Any] = []
    capture: Callable[[Any], None] = lambda e: frames.append(e.view())  # noqa: E731
    info, *_ = run_episode(env, policy, env.seeds.start, spec.seed, on_step=capture)
    name = label or getattr(policy, "name", "policy")
    out = [_captioned(f, f"{name}  step {i}") for i, f in enumerate(frames)]
    outcome = ("success" if info["is_success"] else "collided" if info["collided"]
               else "out of steps")
    progress = f"{name}  {outcome}, route progress {float(info['route_progress']):.0%}"
    out += [_captioned(frames[-1], progress)] * OUTCOME_FRAMES
    return write_mp4(out, path)


def record_videos(
    policies: Sequence[tuple[PolicyKey, Policy]], spec: EvalSpec, path: Path
) -> list[Path]:
    """One video (:func:`record_video`) per policy: ``path`` itself for one policy, else
    ``path`` with each policy's label after its stem (``first-straight.mp4``, ...)."""
    if len(policies) == 1:
        key, policy = policies[0]
        return [record_video(policy, spec, path, key.label)]
    paths = []
    for key, policy in policies:
        slug = re.sub(r"[^A-Za-z0-9._+-]+", "-", key.label).strip("-")
        target = path.with_name(f"{path.stem}-{slug}{path.suffix or '.mp4'}")
        paths.append(record_video(policy, spec, target, key.label))
    return paths


def write_results(
    episodes: Sequence[EpisodeRecord], out: Path, command: str
) -> list[dict[str, Any]]:
    """``episodes.jsonl``, ``summary.json``, ``summary.md``, ``trajectories.png`` and
    ``success.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(episodes)
    lines = "".join(finite_json(e.to_json()).decode() + "\n" for e in episodes)
    atomic_write(out / "episodes.jsonl", lines.encode())
    atomic_write(
        out / "summary.json", finite_json({"command": command, "summary": rows}, indent=2)
    )
    atomic_write(out / "summary.md", markdown_table(rows, command).encode())
    trajectories_figure(episodes, out / "trajectories.png")
    interval_plot(rows, out / "success.png")
    return rows


def print_summary(rows: Sequence[dict[str, Any]], console: Console) -> None:
    """The main columns of the summary as a rich table."""
    table = Table(title="closed loop (95% intervals over worlds and training seeds)")
    for col in ("family", "task", "policy", "n", "success", "progress", "SPL", "coll/100m",
                "clear m", "ms p50"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["family"], r["task"], r["policy"], str(r["episodes"]), cell(r["success"], 2),
            cell(r["route_progress"], 2), cell(r["spl"], 2), cell(r["collisions_per_100m"], 1),
            cell(r["mean_clearance_m"], 2), f"{r['latency_ms_median']:.2f}",
        )
    console.print(table)
