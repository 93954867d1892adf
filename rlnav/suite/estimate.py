"""A rough time model of a suite's units on a 2-core machine, for ``rlnav suite --dry-run``.

The rates are this machine's (AMD EPYC, 2 cores, reproducible mode), measured on the main job
and the committed studies; they say "minutes or hours", not seconds.
"""

from __future__ import annotations

from rlnav.suite.plan import Unit

COLLECT_FRAMES_S = 150.0  # labelled frames per second (rlnav data collect)
DEMO_EPISODES_S = 4.0  # expert demo episodes per second, LeRobot's writing included
# training frames x epochs per second on one torch thread (the main suite, 2026-12-22)
STAGE1_FRAME_EPOCHS_S = 70.0  # two-stage's stage 1 (RGB -> depth and normals)
STAGE2_FRAME_EPOCHS_S = 115.0  # two-stage's classifier on its perception
CLASSIFIER_FRAME_EPOCHS_S = 200.0  # a one-network backbone (direct-rgb, nature-cnn)
PPO_STEPS_S = 90.0  # env steps per second, a small CNN
BC_STEPS_S = 3.0  # optimiser steps of 64 per second
START_S = 8.0  # a process's start (torch and LeRobot imports)
OFFLINE_S = 20.0  # one rlnav eval-offline on a few thousand frames, its figures included
EPISODE_S = 0.28  # one closed-loop test episode in one worker (1,000 took 138 s on 2 workers)


def _setting(unit: Unit, key: str, default: float) -> float:
    args = list(unit.argv)
    for i, a in enumerate(args[:-1]):
        if a == "--set" and args[i + 1].startswith(f"{key}="):
            try:
                return float(args[i + 1].split("=", 1)[1])
            except ValueError:
                return default
    return default


def estimate_s(unit: Unit) -> float:
    """Seconds a unit may take from scratch (see module doc)."""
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
        return START_S + _setting(unit, "total_timesteps", 100_000) / PPO_STEPS_S
    if unit.algo == "bc":
        return START_S + _setting(unit, "steps", 1500) / BC_STEPS_S
    return START_S + 60.0
