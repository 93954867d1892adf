"""Closed-loop model selection for a ``lerobot-train`` run of ``rlnav_bc``.

``rlnav train --algo bc`` keeps, of its evaluations, the checkpoint with the best validation
(success, route progress); ``lerobot-train`` keeps every ``save_freq`` steps and knows no
closed loop. ``rlnav select-checkpoint OUTPUT_DIR`` applies rlnav's rule to its checkpoints:
each ``checkpoints/<step>/pretrained_model`` flies the same validation episodes rlnav's BC flies
(:func:`validation_spec`: the demos' family and task, split ``val``), the best by (success,
route progress) wins (the earliest on a tie, as an evaluation must improve to replace the best),
and ``OUTPUT_DIR/rlnav_selection.json`` records every score and the winner. With the flip
augmentation in the policy's ``forward`` (``flip_augmentation``), that is the recipe of
``rlnav train --algo bc`` without DAgger, trained by LeRobot's own loop.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from rlnav.core.files import atomic_write, read_json
from rlnav.data.format import DatasetError
from rlnav.eval.closed_loop import EvalSpec, PolicyKey, env_for, evaluate_policy
from rlnav.runs.schema import RunError

VAL_SEED = 10_000  # the start seed of BC's validation episodes
SELECTION_FILE = "rlnav_selection.json"
STEP_DIR = re.compile(r"^\d+$")


def validation_spec(family: str, task: str, episodes: int) -> EvalSpec:
    """The validation episodes a BC policy is selected on (``rlnav train --algo bc`` too)."""
    return EvalSpec(family, task, "val", episodes, seed=VAL_SEED)


def checkpoints(output_dir: Path) -> list[tuple[int, Path]]:
    """(step, ``pretrained_model`` folder) of a ``lerobot-train`` output, by step (the ``last``
    link is one of them, so it is skipped)."""
    root = Path(output_dir) / "checkpoints"
    if not root.is_dir():
        raise RunError(f"{root}: no such folder; is {output_dir} a lerobot-train output_dir?")
    found = [
        (int(p.name), p / "pretrained_model")
        for p in root.iterdir()
        if STEP_DIR.match(p.name) and not p.is_symlink() and (p / "pretrained_model").is_dir()
    ]
    if not found:
        raise RunError(f"{root}: no checkpoints/<step>/pretrained_model folders")
    return sorted(found)


def _demos_spec(pretrained: Path) -> tuple[str, str]:
    """(family, task) of the demos a checkpoint was trained on (its train_config.json's
    ``dataset.root``, whose spec says how they were recorded)."""
    from rlnav.demos.schema import load_demo_spec, missing_spec

    path = pretrained / "train_config.json"
    config = read_json(path, RunError)
    root = config.get("dataset", {}).get("root") if isinstance(config, dict) else None
    if not isinstance(root, str) or not root:
        raise RunError(f"{path}: key 'dataset.root' missing; the demos' folder is needed")
    try:
        demo = load_demo_spec(Path(root))
    except DatasetError as exc:
        raise RunError(str(exc)) from None
    if demo is None:
        raise RunError(missing_spec(Path(root)))
    return demo.family, demo.task


def select_checkpoint(output_dir: Path, episodes: int, console: Console) -> dict[str, Any]:
    """Fly every checkpoint of ``output_dir`` on the validation episodes; write and return the
    selection (``checkpoints``: step and scores of each; ``best``: the winner's step and path)."""
    from rlnav.runs import load_policy

    found = checkpoints(output_dir)
    family, task = _demos_spec(found[-1][1])
    spec = validation_spec(family, task, episodes)
    rows: list[dict[str, Any]] = []
    best: tuple[float, float] | None = None
    winner: dict[str, Any] = {}
    for step, folder in found:
        policy = load_policy(folder)
        records = evaluate_policy(policy, PolicyKey("bc"), spec, env=env_for(policy, spec))
        row = {
            "step": step,
            "success": float(np.mean([r.success for r in records])),
            "route_progress": float(np.mean([r.route_progress for r in records])),
            "collided": float(np.mean([r.collided for r in records])),
        }
        rows.append(row)
        console.print(
            f"step {step:>8,}: success {row['success']:.2f}, "
            f"route progress {row['route_progress']:.2f}"
        )
        score = (row["success"], row["route_progress"])
        if best is None or score > best:  # an evaluation must improve to replace the best
            best, winner = score, {"step": step, "path": str(folder)}
    selection = {
        "rule": "best validation (success, route_progress); the earliest on a tie",
        "validation": {"family": family, "task": task, "split": "val", "episodes": episodes,
                       "seed": VAL_SEED},
        "checkpoints": rows,
        "best": winner,
    }
    atomic_write(Path(output_dir) / SELECTION_FILE, json.dumps(selection, indent=2).encode())
    console.print(f"best: {winner['path']} (step {winner['step']:,})")
    return selection
