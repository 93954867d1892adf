"""What each evaluated policy is: the key a result row is filed under (issue 24).

A row of a summary pools training seeds of one policy. Before, the key was (algo, backbone,
fusion, seed) and the row its label: two runs of one algo and backbone but other recipes (PPO's
``num_worlds``, BC's dataset, supervised ``goal_weight``) pooled into one row, the first one's
numbers gone, and a LeRobot checkpoint was always ``fusion none, seed -1``. Now every key holds
a short hash of the resolved recipe less the seed (:func:`recipe_hash`), the same policy given
twice is refused, and two policies of one label but other recipes get the hash in their label
(:func:`keyed`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from rlnav.eval.closed_loop import PolicyKey
from rlnav.world.config import ConfigError

# Settings that do not change what is learned: the torch threads of the training process.
NOT_IDENTITY = frozenset({"threads"})
HASH_CHARS = 8


def _digest(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]


def recipe_hash(record: dict[str, Any], depth: int = 0) -> str:
    """A run record's recipe (less the seed and :data:`NOT_IDENTITY`) as a short hash. A run
    started from another (``init_from``) is identified by that run's algo, backbone and
    recipe hash, not its path (each seed names its own)."""
    from rlnav.runs.schema import RunError, read_record

    recipe = {k: v for k, v in dict(record.get("recipe") or {}).items() if k not in NOT_IDENTITY}
    source = recipe.get("init_from")
    if isinstance(source, str) and source and depth < 4:
        try:
            other = read_record(Path(source))
            recipe["init_from"] = [other["algo"], other["backbone"], recipe_hash(other, depth + 1)]
        except RunError:
            pass  # a path that no longer holds a run: the path is all there is to compare
    core = {k: record.get(k) for k in ("algo", "backbone", "fusion", "frames")}
    return _digest({"recipe": recipe, **core})


def checkpoint_identity(folder: Path) -> tuple[int, str]:
    """(training seed, recipe hash) of a LeRobot ``rlnav_bc`` checkpoint folder: the seed of
    its ``train_config.json`` (-1 when it has none) and a hash of its policy config."""
    from rlnav.core.files import read_json
    from rlnav.core.json_values import is_whole
    from rlnav.runs.schema import RunError

    config = read_json(folder / "config.json", RunError)
    seed = -1
    train = folder / "train_config.json"
    if train.is_file():
        train_cfg = read_json(train, RunError)
        value = train_cfg.get("seed") if isinstance(train_cfg, dict) else None
        if value is not None and not is_whole(value, 0, 2**31 - 1):
            raise RunError(f"{train}: key 'seed' = {value!r}; expected a whole number >= 0")
        seed = -1 if value is None else int(value)
    return seed, _digest({k: v for k, v in config.items() if k != "device"})


def keyed(targets: Sequence[str], keys: Sequence[PolicyKey]) -> list[PolicyKey]:
    """``keys`` (one per target) checked and labelled for one table: the same policy twice (all
    of algo, backbone, fusion, seed and recipe equal) is a ConfigError naming both targets; keys
    that share a label (tag included) but not a recipe get the recipe hash in their tag."""
    seen: dict[PolicyKey, str] = {}
    for target, key in zip(targets, keys, strict=True):
        if key in seen:
            raise ConfigError(
                f"{seen[key]} and {target} are the same policy ({key.label}, seed {key.seed}, "
                f"recipe {key.recipe}); give each once"
            )
        seen[key] = target
    recipes: dict[str, set[str]] = {}
    for key in keys:
        recipes.setdefault(key.label, set()).add(key.recipe)
    return [
        replace(k, tag=f"{k.tag} {k.recipe}".strip()) if len(recipes[k.label]) > 1 else k
        for k in keys
    ]
