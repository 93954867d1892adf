"""A saved optimizer state checked against the live optimizer it is about to be loaded into.

torch's ``Optimizer.load_state_dict`` checks only the number of parameters per group: any
param-group value (a string for ``betas``) and state tensors of any shape are taken, and fail
at the next step, mid-training. :func:`same_structure` holds a saved JSON-like value to the
live object's structure and types; :func:`check_optimizer_state` holds an Adam-style state dict
(``rlnav train --algo ppo``'s ``optimizer.pt``) to the live optimizer's parameters.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from rlnav.runs.schema import RunError


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list | tuple):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def same_structure(path: Path, saved: Any, live: Any, key: str = "") -> None:
    """A RunError naming ``path`` and the key unless ``saved`` (parsed JSON) has ``live``'s
    structure: the same object keys, list lengths and JSON types, numbers finite and >= 0."""
    where = key or "the top level"
    if _kind(saved) != _kind(live):
        raise RunError(f"{path}: {where} is {_kind(saved)}; expected {_kind(live)}")
    if isinstance(live, dict):
        if set(saved) != {str(k) for k in live}:
            raise RunError(f"{path}: {where} has keys {sorted(saved)}; expected {sorted(live)}")
        for k, v in live.items():
            same_structure(path, saved[str(k)], v, f"{key}.{k}" if key else str(k))
    elif isinstance(live, list | tuple):
        if len(saved) != len(live):
            raise RunError(f"{path}: {where} has {len(saved)} items; expected {len(live)}")
        for i, (s, v) in enumerate(zip(saved, live, strict=True)):
            same_structure(path, s, v, f"{key}.{i}" if key else str(i))
    elif _kind(live) == "a number" and not (math.isfinite(saved) and saved >= 0):
        raise RunError(f"{path}: {where} = {saved!r}; expected a finite number >= 0")


def adam_state_shapes(optimizer: Any) -> dict[int, dict[str, tuple[int, ...]]]:
    """Parameter index -> the Adam state tensors (name -> shape) a step gives it."""
    params = [p for group in optimizer.param_groups for p in group["params"]]
    return {
        i: {"exp_avg": tuple(p.shape), "exp_avg_sq": tuple(p.shape), "step": ()}
        for i, p in enumerate(params)
        if p.requires_grad
    }


def check_optimizer_state(path: Path, saved: dict[str, Any], optimizer: Any) -> None:
    """A RunError naming ``path`` unless ``saved`` (a torch optimizer state dict) has the live
    ``optimizer``'s param groups (structure, types, parameters) and, per parameter, the Adam
    state tensors of its shape, finite."""
    import torch

    live = optimizer.state_dict()["param_groups"]
    same_structure(path, saved["param_groups"], live, "param_groups")
    for i, group in enumerate(live):
        if list(saved["param_groups"][i]["params"]) != list(group["params"]):
            raise RunError(f"{path}: param_groups.{i}.params names other parameters")
    shapes = adam_state_shapes(optimizer)
    state = saved["state"]
    if not isinstance(state, dict) or not set(state) <= set(shapes):
        raise RunError(f"{path}: key 'state' holds parameters the optimizer does not have")
    for i, tensors in state.items():
        got = {k: tuple(t.shape) for k, t in tensors.items()} if isinstance(tensors, dict) else {}
        if not isinstance(tensors, dict) or got != shapes[i] or not all(
            isinstance(t, torch.Tensor) and bool(torch.isfinite(t).all()) for t in tensors.values()
        ):
            raise RunError(
                f"{path}: state of parameter {i} is {got}; expected finite tensors {shapes[i]}"
            )
