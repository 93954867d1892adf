"""Typed recipes read from YAML: a dataclass per component, validated on load.

Each recipe field is a :func:`rlnav.core.settings.setting`, the declaration family files and
NavEnv's arguments use too. A misspelt key, a value of the wrong type or one out of its declared
range is a :class:`rlnav.core.settings.ConfigError` that names the file, the key and what is
allowed.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
from pathlib import Path
from typing import Any

from rlnav.core.settings import ConfigError, settings_from, shown
from rlnav.world.config import read_yaml


def recipes_dir(folder: str) -> Path:
    """A top-level data folder (``policies``, ``baselines``) of the checkout or the install."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / folder).is_dir():
        return root / folder
    return Path(str(importlib.resources.files("rlnav") / "_data" / folder))


def load_recipe[T](cls: type[T], path: Path, overrides: dict[str, Any] | None = None) -> T:
    """Read ``path`` into the dataclass ``cls``; ``overrides`` (key: value) win over the file.
    An error names its source: the file and key, or ``--set`` and the key."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such recipe file")
    raw = read_yaml(path) or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of key: value")
    overrides = overrides or {}
    raw.update(overrides)

    def where(key: str) -> tuple[Path, str]:
        return (Path("--set") if key in overrides else path), key

    return settings_from(cls, raw, where)


def recipe_of_record[T](cls: type[T], record: dict[str, Any], path: Path) -> T:
    """A run's recorded ``recipe`` (from its ``config.json`` at ``path``) checked as a recipe
    file is: types and ranges, an error naming ``recipe.KEY``. Keys this version does not
    know (a run of another rlnav version) are left out, missing ones take their defaults."""
    raw = record.get("recipe")
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: key 'recipe' = {shown(raw)}; expected a mapping")
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    return settings_from(
        cls, {k: v for k, v in raw.items() if k in known}, lambda key: (path, f"recipe.{key}")
    )


def train_command(algo: str, backbone: str, seed: int, out: Path, cfg: Any, defaults: Any) -> str:
    """The ``rlnav train`` command that trains a run again, as its ``config.json`` records it:
    ``--set KEY=VALUE`` for every setting of ``cfg`` (a recipe dataclass) that differs from
    ``defaults`` (the packaged recipe's), each value as YAML flow text, which ``--set`` reads
    back to the same value."""
    import shlex

    words = ["rlnav", "train", "--algo", algo, "--backbone", backbone, "--seed", str(seed)]
    words += ["--out", str(out)]
    ours, base = dataclasses.asdict(cfg), dataclasses.asdict(defaults)
    for key, value in ours.items():
        if value != base.get(key):
            words += ["--set", f"{key}={set_text(value)}"]
    return shlex.join(words)


def set_text(value: Any) -> str:
    """``value`` as one line of YAML flow text, which ``--set KEY=TEXT`` reads back to it."""
    import yaml

    text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
    return text.removesuffix("...").strip()
