"""Typed recipes read from YAML: a dataclass per component, validated on load.

A misspelt key, a value of the wrong type or one out of its declared range is a
:class:`rlnav.world.config.ConfigError` that names the file, the key and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.resources
from collections.abc import Callable
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

from rlnav.world.config import ConfigError, read_yaml, shown, unknown_key_error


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


def settings_from[T](
    cls: type[T], raw: dict[Any, Any], where: Callable[[str], tuple[Path, str]]
) -> T:
    """The dataclass ``cls`` from the mapping ``raw``, every value checked against its type,
    range and choices; ``where(key)`` names (file, key) in an error."""
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = get_type_hints(cls)
    values = {}
    for key, value in raw.items():
        src, name = where(str(key))
        if key not in fields:
            raise unknown_key_error(src, str(key), "a setting of " + cls.__name__, list(fields))
        want = hints[key]
        if get_origin(want) in (dict, list):  # nested settings (policy_kwargs, sizes)
            values[key] = _nested(src, name, value, want)
            continue
        ok = (
            (isinstance(value, want) and not (want is int and isinstance(value, bool)))
            if (want in (int, str, bool))
            else (want is float and isinstance(value, int | float) and not isinstance(value, bool))
        )
        if not ok:
            raise ConfigError(
                f"{src}: key '{name}' = {shown(value)} is not valid; expected "
                f"{getattr(want, '__name__', want)}"
            )
        low, high = fields[key].metadata.get("low"), fields[key].metadata.get("high")
        if low is not None and not low <= value <= high:
            raise ConfigError(
                f"{src}: key '{name}' = {shown(value)} is out of range; expected "
                f"{getattr(want, '__name__', want)} in [{low}, {high}]"
            )
        choices = fields[key].metadata.get("choices")
        if choices is not None and value not in choices:
            raise ConfigError(
                f"{src}: key '{name}' = {shown(value)} is not valid; expected one of "
                + ", ".join(map(str, choices))
            )
        values[key] = float(value) if want is float else value
    return cls(**values)


def _nested(path: Path, key: str, value: Any, want: Any) -> Any:
    """A mapping or list setting: its container type and, for ``list[int]`` and the like, the
    type of every element."""
    origin = get_origin(want)
    if not isinstance(value, origin):
        kind = "a mapping" if origin is dict else "a list"
        raise ConfigError(f"{path}: key '{key}' = {shown(value)} is not valid; expected {kind}")
    args = get_args(want)
    if origin is list and args and args[0] in (int, float, str):
        elem = args[0]
        bad = [
            v for v in value
            if isinstance(v, bool) or not isinstance(v, (int, float) if elem is float else elem)
        ]
        if bad:
            raise ConfigError(
                f"{path}: key '{key}' holds {shown(bad[0])}; expected a list of {elem.__name__}"
            )
    return value


def setting(
    default: Any,
    low: float | None = None,
    high: float | None = None,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """A recipe setting with an optional allowed range or set of allowed values (a mapping or
    list default is copied for each recipe)."""
    metadata = {"low": low, "high": high, "choices": choices}
    if isinstance(default, dict | list):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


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
