"""The resumable state of a supervised run (``checkpoint.pt``), checked before it is loaded.

``rlnav train --algo supervised --resume`` continues from the checkpoint the last finished epoch
wrote: the model, the optimizer of the phase it was in, the phase and epoch, the phase's best
weights and score so far and the history of every epoch. torch loads it without running pickled
code (``weights_only=True``) but takes anything it holds: weights of another shape (a traceback
in ``load_state_dict``), a phase past the last (an ``IndexError``), history that is not JSON,
an optimizer state that fails at the next step. :func:`read_checkpoint` holds every part to the
live model and phases first and raises one :class:`~rlnav.runs.schema.RunError` naming the file
and the key.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from rlnav.core.files import MAX_JSON_DEPTH, nesting_depth
from rlnav.core.json_values import is_finite, is_whole
from rlnav.runs.optimizer_state import check_optimizer_state
from rlnav.runs.schema import RunError, check_finite, check_row, load_checkpoint

KEYS = ("model", "optim", "phase", "epoch", "best_state", "best_score", "history")
HISTORY_COLUMNS = {
    "epoch": "count",
    "train_loss": "real",  # stage 1 (depth and normals) has negative losses
    "val_loss": "real",
    "val_score": "real",
    "samples_per_s": "nonnegative",
    "data_wait_share": "fraction",
}


@dataclass
class Resumed:
    """What a checked checkpoint resumes: the model's weights, the phase index and the epoch to
    start from, the phase's best so far (``{"state": weights, "score": float}``), the history
    rows and the optimizer state of that phase."""

    model: dict[str, torch.Tensor]
    phase: int
    next_epoch: int
    best: dict[str, Any]
    history: list[dict[str, Any]]
    optim: dict[str, Any]


def _check_weights(path: Path, key: str, saved: Any, live: dict[str, torch.Tensor]) -> None:
    """``saved`` must be the live state dict's tensors: the same names, shapes and dtypes,
    floating ones finite (:func:`~rlnav.runs.schema.check_finite`)."""
    if not isinstance(saved, dict) or set(saved) != set(live):
        got = sorted(saved)[:3] if isinstance(saved, dict) else type(saved).__name__
        raise RunError(f"{path}: key {key!r} holds other tensors than the model's ({got}...)")
    for name, want in live.items():
        t = saved[name]
        if not isinstance(t, torch.Tensor) or t.shape != want.shape or t.dtype != want.dtype:
            shape = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise RunError(
                f"{path}: key '{key}.{name}' is {shape}; expected {want.dtype} {tuple(want.shape)}"
            )
    check_finite(path, ((f"{key}.{name}", t) for name, t in saved.items()))


def _history(path: Path, text: Any, names: list[str]) -> list[dict[str, Any]]:
    if not isinstance(text, str) or len(text) > 64 << 20:
        raise RunError(f"{path}: key 'history' must be the epochs' rows as JSON text")
    try:
        rows = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise RunError(f"{path}: key 'history' is not valid JSON") from None
    if not isinstance(rows, list) or nesting_depth(rows, MAX_JSON_DEPTH) > 3:
        raise RunError(f"{path}: key 'history' must be a list of epoch rows")
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or row.get("phase") not in names:
            raise RunError(f"{path}: key 'history.{i}.phase' must be one of {names}")
        check_row(
            path, f"history.{i}", {k: v for k, v in row.items() if k != "phase"}, HISTORY_COLUMNS
        )
    return rows


def read_checkpoint(
    path: Path,
    model: torch.nn.Module,
    phases: list[Any],
    make_optimizer: Callable[[Any], torch.optim.Optimizer],
) -> Resumed:
    """``checkpoint.pt`` at ``path`` checked against the live ``model`` and its training
    ``phases`` (each with ``name``, ``epochs``, ``params``); ``make_optimizer(phase)`` builds
    the optimizer training makes for a phase, whose state the saved one must fit."""
    ckpt = load_checkpoint(path, KEYS)
    if set(ckpt) != set(KEYS):
        raise RunError(f"{path}: keys {sorted(ckpt)}; expected {sorted(KEYS)}")
    phase, epoch = ckpt["phase"], ckpt["epoch"]
    if not is_whole(phase, 0, len(phases) - 1):
        raise RunError(f"{path}: key 'phase' = {phase!r}; expected 0 to {len(phases) - 1}")
    if not is_whole(epoch, 0, phases[phase].epochs - 1):
        raise RunError(
            f"{path}: key 'epoch' = {epoch!r}; expected 0 to {phases[phase].epochs - 1} "
            f"(phase {phases[phase].name} trains {phases[phase].epochs})"
        )
    live = model.state_dict()
    _check_weights(path, "model", ckpt["model"], live)
    _check_weights(path, "best_state", ckpt["best_state"], live)
    if not is_finite(ckpt["best_score"]):
        raise RunError(f"{path}: key 'best_score' = {ckpt['best_score']!r}; expected a number")
    names = [p.name for p in phases]
    history = _history(path, ckpt["history"], names)
    if not history or (history[-1]["phase"], history[-1]["epoch"]) != (names[phase], epoch):
        raise RunError(f"{path}: key 'history' does not end at phase {names[phase]} epoch {epoch}")
    optim = ckpt["optim"]
    if not isinstance(optim, dict) or set(optim) != {"state", "param_groups"}:
        raise RunError(f"{path}: key 'optim' must be an optimizer state (state, param_groups)")
    check_optimizer_state(path, optim, make_optimizer(phases[phase]))
    best = {"state": ckpt["best_state"], "score": float(ckpt["best_score"])}
    return Resumed(ckpt["model"], phase, epoch + 1, best, history, optim)
