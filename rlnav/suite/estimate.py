"""How long a suite's units take, for ``rlnav suite --dry-run`` and the order units start in.

A unit that a previous run of the suite, or of a suite it includes, already made has its
measured wall time in that suite's ``units.json`` (the unit's folder name is its identity:
settings, inputs and rlnav's version), and that time is its estimate. Any other unit gets a
rough model's: rates of this machine (AMD EPYC, 2 cores, reproducible mode) measured on the main
job and the committed studies, which say "minutes or hours", not seconds. A measured time is
what that run took, with whatever else the machine ran beside it: the ppo and bc suites ran
side by side, and their units took about twice what the same units took alone in the route
suite.

:func:`makespan_s` plays the executor's schedule (a unit starts once the units it reads are
finished, the longest ready unit first, ``workers`` at once) on those estimates.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from rlnav.suite.plan import Unit
from rlnav.suite.spec import SuiteSpec

UNITS_FILE = "units.json"  # in the results folder: each unit's wall time, summed over attempts

COLLECT_FRAMES_S = 150.0  # labelled frames per second (rlnav data collect)
DEMO_EPISODES_S = 4.0  # expert demo episodes per second, LeRobot's writing included
# training frames x epochs per second on one torch thread (the main suite, 2026-12-22)
STAGE1_FRAME_EPOCHS_S = 70.0  # two-stage's stage 1 (RGB -> depth and normals)
STAGE2_FRAME_EPOCHS_S = 115.0  # two-stage's classifier on its perception
CLASSIFIER_FRAME_EPOCHS_S = 200.0  # a one-network backbone (direct-rgb, nature-cnn)
PPO_STEPS_S = 90.0  # env steps per second on a frozen backbone (two-stage: 97 alone)
PPO_TRAINED_STEPS_S = 36.0  # the same when PPO trains the backbone too (scratch, finetune)
BC_STEPS_S = 3.0  # optimiser steps of 64 per second
START_S = 8.0  # a process's start (torch and LeRobot imports)
OFFLINE_S = 20.0  # one rlnav eval-offline on a few thousand frames, its figures included
# one closed-loop test episode in one worker, by what the policy runs each step (the route
# suite's 200 route episodes per family, 2026-12-24; the main suite's weaker policies crash
# sooner: 1,000 of its episodes took 138 s on 2 workers)
TWO_STAGE_EPISODE_S = 1.6  # stage 1 and stage 2 each step (1.5-1.7 measured)
ONE_NETWORK_EPISODE_S = 0.7  # direct-rgb, nature-cnn, oracle (direct-rgb's 0.69)
REFERENCE_EPISODE_S = 0.2  # random, straight, the route follower and the expert


def episode_s(unit: Unit | None) -> float:
    """Seconds one test episode of a run (None: a reference policy) may take in one worker."""
    if unit is None:
        return REFERENCE_EPISODE_S
    return TWO_STAGE_EPISODE_S if unit.backbone.startswith("two-stage") else ONE_NETWORK_EPISODE_S


def _text(unit: Unit, key: str) -> str | None:
    """The value a unit's ``--set KEY=VALUE`` gives ``key``, or None."""
    args = list(unit.argv)
    for i, a in enumerate(args[:-1]):
        if a == "--set" and args[i + 1].startswith(f"{key}="):
            return args[i + 1].split("=", 1)[1]
    return None


def _setting(unit: Unit, key: str, default: float) -> float:
    try:
        return float(_text(unit, key) or default)
    except ValueError:
        return default


def measured_s(spec: SuiteSpec, results: Path | None = None) -> dict[str, float]:
    """Seconds each unit took, by its folder's name, as recorded in the ``units.json`` of the
    folders of ``spec``'s included suites, its own and ``results`` (a later file's entry
    replaces an earlier's); units that failed are left out."""
    files = [p.parent / UNITS_FILE for p in (*spec.includes, spec.path.resolve())]
    if results is not None:
        files.append(results / UNITS_FILE)
    times: dict[str, float] = {}
    for file in dict.fromkeys(f.resolve() for f in files):
        try:
            units = json.loads(file.read_text())
        except (OSError, ValueError):
            continue  # not run yet (or unreadable): the model estimates its units
        if not isinstance(units, dict):
            continue
        for name, entry in units.items():
            if not isinstance(entry, dict) or entry.get("exit") != 0:
                continue
            seconds = entry.get("seconds")
            if isinstance(seconds, int | float):
                times[name] = float(seconds)
    return times


def estimate_s(unit: Unit, measured: Mapping[str, float] | None = None) -> float:
    """Seconds a unit may take from scratch: its time in ``measured`` (by folder name, see
    :func:`measured_s`) when there, else the rough model's (see module doc)."""
    if measured and unit.folder.name in measured:
        return measured[unit.folder.name]
    args = list(unit.argv)
    if unit.kind == "data":
        return START_S + float(args[args.index("--frames") + 1]) / COLLECT_FRAMES_S
    if unit.kind == "demos":
        return START_S + float(args[args.index("--episodes") + 1]) / DEMO_EPISODES_S
    if unit.kind == "offline":
        return START_S + OFFLINE_S
    if unit.algo == "supervised":
        frames = _setting(unit, "train_frames", 6000)
        epochs, stage1 = _setting(unit, "epochs", 12), _setting(unit, "stage1_epochs", 12)
        if unit.backbone.startswith("two-stage"):
            return START_S + frames * (
                stage1 / STAGE1_FRAME_EPOCHS_S + epochs / STAGE2_FRAME_EPOCHS_S
            )
        return START_S + frames * epochs / CLASSIFIER_FRAME_EPOCHS_S
    if unit.algo == "ppo":
        rate = PPO_STEPS_S if _text(unit, "backbone_mode") == "frozen" else PPO_TRAINED_STEPS_S
        return START_S + _setting(unit, "total_timesteps", 100_000) / rate
    if unit.algo == "bc":
        return START_S + _setting(unit, "steps", 1500) / BC_STEPS_S
    return START_S + 60.0


def longest_first(units: Iterable[Unit], seconds: Mapping[Path, float]) -> list[Unit]:
    """``units`` by estimated seconds (by folder), the longest first; ties keep their order."""
    return sorted(units, key=lambda u: -seconds.get(u.folder, 0.0))


def makespan_s(
    units: Sequence[Unit],
    seconds: Mapping[Path, float],
    workers: int,
    finished: Iterable[Path] = (),
    running_left: Mapping[Path, float] | None = None,
) -> float:
    """Seconds until the last of ``units`` ends when ``workers`` run at once and each unit
    takes ``seconds[unit.folder]``, scheduled as the executor does (see module doc); units in
    ``finished`` take none; ``running_left``: units already running (not in ``units``) and
    the seconds each has left. Units whose inputs never finish are left out."""
    done = set(finished)
    todo = [u for u in units if u.folder not in done]
    # (end, submission order, folder)
    running = [(s, i, f) for i, (f, s) in enumerate((running_left or {}).items())]
    heapq.heapify(running)
    clock, started = 0.0, len(running)
    while todo or running:
        ready = [u for u in todo if all(n in done for n in u.needs)]
        for unit in longest_first(ready, seconds)[: max(0, workers - len(running))]:
            todo.remove(unit)
            heapq.heappush(running, (clock + seconds.get(unit.folder, 0.0), started, unit.folder))
            started += 1
        if not running:
            break
        clock, _, folder = heapq.heappop(running)
        done.add(folder)
    return clock
