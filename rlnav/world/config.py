"""Family parameters, read from ``envs/<family>.yaml`` and validated on load.

Each family's parameters are a typed dataclass whose fields are :mod:`rlnav.core.settings`
declarations, the mechanism recipes and NavEnv's arguments use too. A value is a number or a
``[low, high]`` range that a world draws from (:func:`~rlnav.core.settings.drawn`). A misspelt
key, a value out of range or overlapping seed splits raise :class:`ConfigError` naming the file,
the key, the value and what is allowed.
"""

from __future__ import annotations

import difflib
import importlib.resources
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rlnav.core.files import nesting_depth
from rlnav.core.settings import (
    ConfigError,
    drawn,
    key_text,
    setting,
    settings_from,
    shown,
)

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class CorridorParams:
    """Straight and bent corridors with side openings (alcoves)."""

    width_m: tuple[float, float] = drawn((1.2, 3.0), 0.8, 6.0, "corridor width")
    segment_length_m: tuple[float, float] = drawn((4.0, 9.0), 2.0, 30.0, "length between bends")
    bends: tuple[float, float] = drawn((0, 3), 0, 6, "number of bends", integer=True)
    bend_angle_deg: tuple[float, float] = drawn((25.0, 90.0), 0.0, 90.0, "turn at each bend")
    side_openings: tuple[float, float] = drawn((0, 3), 0, 10, "openings into alcoves", integer=True)
    opening_width_m: tuple[float, float] = drawn((0.9, 1.8), 0.6, 4.0, "width of an opening")
    alcove_depth_m: tuple[float, float] = drawn((0.8, 2.5), 0.3, 5.0, "depth behind an opening")
    wall_thickness_m: tuple[float, float] = drawn(0.15, 0.05, 1.0, "wall thickness")
    ceiling_height_m: tuple[float, float] = drawn((2.4, 3.2), 1.5, 6.0, "ceiling height")


@dataclass(frozen=True)
class OfficeParams:
    """Rooms in a chain, joined by doors, with furniture boxes."""

    rooms: tuple[float, float] = drawn((2, 4), 2, 8, "rooms on the route", integer=True)
    room_size_m: tuple[float, float] = drawn((3.0, 6.0), 2.0, 12.0, "room side length")
    door_width_m: tuple[float, float] = drawn((0.78, 1.2), 0.7, 3.0, "door width")
    furniture_per_room: tuple[float, float] = drawn(
        (1, 4), 0, 12, "furniture boxes per room", integer=True
    )
    furniture_size_m: tuple[float, float] = drawn((0.4, 1.4), 0.1, 3.0, "furniture side")
    route_clearance_m: tuple[float, float] = drawn(
        0.45, 0.3, 2.0, "free space kept each side of the route"
    )
    wall_thickness_m: tuple[float, float] = drawn(0.12, 0.05, 1.0, "wall thickness")
    ceiling_height_m: tuple[float, float] = drawn((2.4, 3.0), 1.5, 6.0, "ceiling height")


@dataclass(frozen=True)
class ClutterParams:
    """An open strip strewn with pillars and boxes."""

    length_m: tuple[float, float] = drawn((14.0, 26.0), 5.0, 100.0, "strip length")
    width_m: tuple[float, float] = drawn((4.0, 8.0), 2.0, 30.0, "strip width")
    density_per_m2: tuple[float, float] = drawn((0.08, 0.25), 0.0, 1.0, "obstacles per m^2")
    pillar_fraction: tuple[float, float] = drawn(0.5, 0.0, 1.0, "share of pillars (vs boxes)")
    pillar_radius_m: tuple[float, float] = drawn((0.1, 0.35), 0.05, 1.5, "pillar radius")
    box_size_m: tuple[float, float] = drawn((0.3, 1.0), 0.1, 3.0, "box side")
    route_clearance_m: tuple[float, float] = drawn(
        0.5, 0.3, 2.0, "free space kept each side of the route"
    )
    waypoint_spacing_m: tuple[float, float] = drawn(
        (2.5, 4.0), 1.0, 10.0, "distance between route waypoints"
    )
    wall_thickness_m: tuple[float, float] = drawn(0.15, 0.05, 1.0, "wall thickness")
    ceiling_height_m: tuple[float, float] = drawn((2.6, 3.5), 1.5, 6.0, "ceiling height")


@dataclass(frozen=True)
class BuildingParams:
    """A floor of an office building: a grid of rooms with corridors between every row and
    column of them, so that corridors meet, form loops and end at the outer wall; each room
    opens by doors onto the corridors beside it, and holds furniture."""

    # at least 3 x 3: two corridors each way make the loop the route tours
    room_columns: tuple[float, float] = drawn((3, 5), 3, 8, "rooms along x", integer=True)
    room_rows: tuple[float, float] = drawn((3, 4), 3, 8, "rooms along y", integer=True)
    room_size_m: tuple[float, float] = drawn((3.5, 6.0), 2.0, 12.0, "room side length")
    corridor_width_m: tuple[float, float] = drawn((1.6, 2.6), 1.0, 5.0, "corridor width")
    door_width_m: tuple[float, float] = drawn((0.78, 1.2), 0.7, 3.0, "door width")
    doors_per_room: tuple[float, float] = drawn(
        (1, 2), 1, 4, "doors of a room onto corridors (one: a dead end)", integer=True
    )
    furniture_per_room: tuple[float, float] = drawn(
        (1, 4), 0, 12, "furniture boxes per room", integer=True
    )
    furniture_size_m: tuple[float, float] = drawn((0.4, 1.4), 0.1, 3.0, "furniture side")
    route_clearance_m: tuple[float, float] = drawn(
        0.45, 0.3, 2.0, "free space kept from a room's doors to its centre"
    )
    wall_thickness_m: tuple[float, float] = drawn(0.12, 0.05, 1.0, "wall thickness")
    ceiling_height_m: tuple[float, float] = drawn((2.4, 3.0), 1.5, 6.0, "ceiling height")


@dataclass(frozen=True)
class MixedParams:
    """A mixture: each world is drawn from one of the other families, by weight."""

    corridor_weight: float = setting(1.0, 0.0, 100.0, "weight of corridor worlds, one number")
    office_weight: float = setting(1.0, 0.0, 100.0, "weight of office worlds, one number")
    clutter_weight: float = setting(1.0, 0.0, 100.0, "weight of clutter worlds, one number")


PARAMS_CLASSES: dict[str, type] = {
    "corridor": CorridorParams,
    "office": OfficeParams,
    "clutter": ClutterParams,
    "mixed": MixedParams,
    "building": BuildingParams,
}


@dataclass(frozen=True)
class FamilyConfig:
    """A family as read from its YAML file.

    Attributes:
        name: family name.
        params: the family's parameter dataclass.
        splits: split name -> seeds ``range(first, last)``; the ranges are disjoint.
        source: the file it came from.
    """

    name: str
    params: Any
    splits: dict[str, range]
    source: Path


MAX_YAML_BYTES = 1 << 20  # a family or recipe file is a few hundred bytes
MAX_YAML_DEPTH = 32


class _NoAliasLoader(yaml.SafeLoader):
    """PyYAML's safe loader refusing aliases (``*name``): a value built from nested aliases
    is small on disk and huge once expanded (the "billion laughs")."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.composer.ComposerError(
                None, None, "YAML aliases (*name) are not accepted in rlnav files", mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        # PyYAML keeps the last of two equal keys; a file holding both is refused instead
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, list | dict):
                continue  # unhashable: construct_mapping's own error names it
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


def read_yaml(path: Path) -> Any:
    """The YAML document of ``path`` (safe types, no aliases, at most 1 MiB and 32 levels
    deep), or a one-line ConfigError naming the file."""
    path = Path(path)
    try:
        data = path.read_bytes()
        if len(data) > MAX_YAML_BYTES:
            raise ConfigError(f"{path}: {len(data):,} bytes; a YAML file here is under 1 MiB")
        text = data.decode("utf-8")
        raw = yaml.load(text, Loader=_NoAliasLoader)  # a SafeLoader: plain types only
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (expected UTF-8 YAML)") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise ConfigError(f"{path}: not valid YAML ({exc.__class__.__name__}: {first})") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror})") from None
    if nesting_depth(raw, MAX_YAML_DEPTH) > MAX_YAML_DEPTH:
        raise ConfigError(f"{path}: nested more than {MAX_YAML_DEPTH} levels deep")
    return raw


def envs_dir() -> Path:
    """The folder of family YAML files: the checkout's ``envs/`` or the installed copy."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "envs").is_dir():
        return root / "envs"  # a source checkout: the editable YAML files
    return Path(str(importlib.resources.files("rlnav") / "_data" / "envs"))


def known_families() -> list[str]:
    """Names of the built-in families."""
    return sorted(PARAMS_CLASSES)


def _unknown(kind: str, value: str, known: list[str]) -> str:
    close = difflib.get_close_matches(value, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown {kind} {shown(value)}{hint}; known: {', '.join(known)}"


def resolve_family_path(family: str | Path) -> Path:
    """The YAML path for a family name, or the given path if it names a .yaml file."""
    path = Path(family)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise ConfigError(f"{path}: no such family file")
        return path
    if str(family) not in PARAMS_CLASSES:
        raise ConfigError(_unknown("world family", str(family), known_families()))
    return envs_dir() / f"{family}.yaml"


def checked_whole(name: str, value: Any, low: int, high: int) -> int:
    """``value`` as an int in [low, high], or a ConfigError naming the setting ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not (
        low <= value <= high
    ):
        raise ConfigError(f"{name} must be a whole number in [{low}, {high}], got {value!r}")
    return int(value)


def checked_real(name: str, value: Any, low: float, high: float, low_open: bool = False) -> float:
    """``value`` as a finite float in [low, high] ((low, high] with ``low_open``), or a
    ConfigError naming the setting ``name``."""
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    v = float(value) if ok else float("nan")
    if not (math.isfinite(v) and (low < v if low_open else low <= v) and v <= high):
        span = f"({low:g}, {high:g}]" if low_open else f"[{low:g}, {high:g}]"
        raise ConfigError(f"{name} must be a number in {span}, got {value!r}")
    return v


def parse_params(cls: type, raw: Any, path: Path, prefix: str = "params") -> Any:
    """Validate a mapping of raw YAML values into the parameter dataclass ``cls``."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: key '{prefix}' must be a mapping of parameter: value")
    what = "a parameter of " + cls.__name__
    return settings_from(cls, raw, lambda key: (path, f"{prefix}.{key}"), what)


def _parse_splits(raw: Any, path: Path) -> dict[str, range]:
    if not isinstance(raw, dict) or set(raw) != set(SPLITS):
        got = sorted(raw) if isinstance(raw, dict) else raw
        raise ConfigError(
            f"{path}: key 'splits' must map exactly {', '.join(SPLITS)} to "
            f"[first, last) seed ranges; got {shown(got)}"
        )
    splits = {}
    for name in SPLITS:
        v = raw[name]
        if (
            not isinstance(v, list)
            or len(v) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)
            or not 0 <= v[0] < v[1] <= MAX_SEED
        ):
            raise ConfigError(
                f"{path}: key 'splits.{name}' = {shown(v)} is not valid; expected "
                f"[first, last) with 0 <= first < last <= {MAX_SEED}, whole numbers"
            )
        splits[name] = range(v[0], v[1])
    ordered = sorted(splits.items(), key=lambda kv: kv[1].start)
    for (a, ra), (b, rb) in itertools.pairwise(ordered):
        if rb.start < ra.stop:
            raise ConfigError(
                f"{path}: key 'splits': {a} [{ra.start}, {ra.stop}) and {b} "
                f"[{rb.start}, {rb.stop}) overlap; seed ranges must be disjoint"
            )
    return splits


MAX_SEED = 2**31 - 1  # world seeds: a family's ranges stay within int32 (collect stores them so)
_FAMILY_CACHE: dict[tuple[str, int, int], FamilyConfig] = {}


def load_family(family: str | Path) -> FamilyConfig:
    """Read and validate a family's YAML file, by family name or by path.

    Parsed files are kept (keyed by path, size and modification time), so that a mixed world's
    member family is not parsed again at every reset; an edited file is read again.
    """
    path = resolve_family_path(family)
    try:
        stat = path.stat()
    except OSError:
        stat = None
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size) if stat else None
    if key is not None and key in _FAMILY_CACHE:
        return _FAMILY_CACHE[key]
    config = _read_family(path)
    if key is not None:
        _FAMILY_CACHE[key] = config
    return config


def _read_family(path: Path) -> FamilyConfig:
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping with keys family, splits, params")
    allowed = {"family", "splits", "params"}
    for key in raw:
        if key not in allowed:
            raise ConfigError(
                f"{path}: key {key_text(key)} is not allowed here; allowed: "
                + ", ".join(sorted(allowed))
            )
    name = raw.get("family")
    if not isinstance(name, str) or name not in PARAMS_CLASSES:
        raise ConfigError(
            f"{path}: key 'family': " + _unknown("world family", str(name), known_families())
        )
    params = parse_params(PARAMS_CLASSES[name], raw.get("params"), path)
    return FamilyConfig(
        name=name, params=params, splits=_parse_splits(raw.get("splits"), path), source=path
    )
