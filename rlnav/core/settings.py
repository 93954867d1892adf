"""Settings: one way to declare what a value may be and to check it.

Family files (``envs/*.yaml``), recipes (``policies/*.yaml``, suite specs) and NavEnv's own
arguments are all dataclasses whose fields are made by :func:`setting`. A field's type is its
annotation (``int``, ``float``, ``str``, ``bool``, ``X | None``, ``list[int]``, ``dict[...]``);
the field declares its range, its allowed values, a list's length, a one-line description and
whether a world draws it from a ``[low, high]`` range (``drawn``, a family parameter).
:func:`settings_from` builds the dataclass from a mapping and checks every value against that
declaration; a wrong one is a :class:`ConfigError` of one line that names the source (a file,
``--set``, ``NavEnv``), the key, the value and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import reprlib
import types
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import numpy as np


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names the file, key and fix."""


Where = Callable[[str], tuple["str | Path", str]]


def setting(
    default: Any,
    low: float | None = None,
    high: float | None = None,
    doc: str = "",
    *,
    choices: Sequence[Any] | None = None,
    length: int | tuple[int, int] | None = None,
    drawn: bool = False,
    integer: bool = False,
    low_open: bool = False,
) -> Any:
    """A dataclass field declaring the values a setting allows.

    Args:
        default: the value when the key is absent (a mapping or list is copied per instance;
            a ``drawn`` number ``v`` is the range ``(v, v)``).
        low, high: the allowed range of a number, of each element of a list of numbers, and of
            both ends of a ``drawn`` range (``low_open``: ``low`` itself is refused).
        doc: what the setting is, in units (shown in errors and tables).
        choices: the allowed values (of each element, for a list).
        length: a list's length, exact or ``(fewest, most)``.
        drawn: a family parameter: one number or a ``[low, high]`` range a world draws from,
            stored as the pair ``(low, high)``; ``integer`` asks for whole numbers.
    """
    meta = {
        "low": low, "high": high, "doc": doc, "length": length, "drawn": drawn,
        "integer": integer, "low_open": low_open,
        "choices": None if choices is None else tuple(choices),
    }
    if drawn and not isinstance(default, tuple):
        default = (default, default)
    if isinstance(default, dict | list):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def drawn(
    default: float | tuple[float, float], low: float, high: float, doc: str, integer: bool = False
) -> Any:
    """A family parameter: one number or a ``[low, high]`` range that a world draws from, each
    end within ``[low, high]`` (:func:`setting` with ``drawn``)."""
    return setting(default, low, high, doc, drawn=True, integer=integer)


def settings_from[T](
    cls: type[T], raw: dict[Any, Any], where: Where, what: str | None = None
) -> T:
    """The dataclass ``cls`` from the mapping ``raw``, every value checked against its field's
    declaration (:func:`setting`); ``where(key)`` gives the (source, key name) an error shows,
    ``what`` how an unknown key is described (default "a setting of CLS")."""
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = get_type_hints(cls)
    values = {}
    for key, value in raw.items():
        src, name = where(str(key))
        if key not in fields:
            what = what or f"a setting of {cls.__name__}"
            raise unknown_key_error(src, name, what, list(fields))
        values[key] = checked_value(fields[key], hints[key], value, src, name)
    return cls(**values)


def checked_value(
    spec: dataclasses.Field, want: Any, value: Any, src: str | Path, name: str
) -> Any:
    """``value`` checked against the field ``spec`` of type ``want`` and returned as the field
    holds it (a number as int or float, a sequence as a list, a drawn value as a pair)."""
    meta = spec.metadata
    if meta.get("drawn"):
        return _drawn(src, name, value, meta)
    if _optional(want):
        if value is None:
            return None
        want = next(a for a in get_args(want) if a is not type(None))
    origin = get_origin(want)
    if origin is dict:
        if not isinstance(value, dict):
            raise _invalid(src, name, value, "a mapping", meta)
        return value
    if origin is list or (origin is tuple and get_args(want)[-1:] == (Ellipsis,)):
        items = _listed(src, name, value, get_args(want), meta)
        return tuple(items) if origin is tuple else items
    return _scalar(src, name, value, want, meta)


def bounds(cls: type, key: str) -> tuple[Any, Any]:
    """The declared ``(low, high)`` of the setting ``key`` of ``cls`` (for a command-line flag
    that takes the same value)."""
    spec = {f.name: f for f in dataclasses.fields(cls)}[key]
    return spec.metadata["low"], spec.metadata["high"]


def _optional(want: Any) -> bool:
    return get_origin(want) in (Union, types.UnionType) and type(None) in get_args(want)


def _scalar(src: str | Path, name: str, value: Any, want: Any, meta: Any) -> Any:
    if want is bool:
        ok = isinstance(value, bool | np.bool_)
    elif want is int:
        ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    elif want is float:
        ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
            value, bool | np.bool_
        )
    else:
        ok = isinstance(value, want)
    if not ok:
        raise _invalid(src, name, value, getattr(want, "__name__", str(want)), meta)
    out = want(value) if want in (bool, int, float) else value
    _in_range(src, name, value, out, getattr(want, "__name__", str(want)), meta)
    choices = meta.get("choices")
    if choices is not None and out not in choices:
        raise _invalid(src, name, value, "one of " + ", ".join(map(str, choices)), meta)
    return out


def _in_range(src: str | Path, name: str, shown_value: Any, v: Any, kind: str, meta: Any) -> None:
    low, high = meta.get("low"), meta.get("high")
    if low is None and high is None:
        return
    low_ok = low is None or (low < v if meta.get("low_open") else low <= v)
    if not (low_ok and (high is None or v <= high)):  # NaN fails both
        lo, hi = _num(low), _num(high)
        span = f"({lo}, {hi}]" if meta.get("low_open") else f"[{lo}, {hi}]"
        raise ConfigError(
            f"{src}: key '{name}' = {shown(shown_value)} is out of range; expected {kind} in "
            f"{span}" + _about(meta)
        )


def _listed(src: str | Path, name: str, value: Any, args: tuple, meta: Any) -> list[Any]:
    elem = args[0] if args else Any
    length = meta.get("length")
    fewest, most = (length, length) if isinstance(length, int) else (length or (0, None))
    kind = f"a list of {elem.__name__}" if elem in (int, float, str, bool) else "a list"
    if length is not None:
        count = str(fewest) if fewest == most else f"{fewest} to {most}"
        kind = f"a list of {count} {getattr(elem, '__name__', 'value')}"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple) or not (
        fewest <= len(value) and (most is None or len(value) <= most)
    ):
        raise _invalid(src, name, value, kind, meta)
    if elem not in (int, float, str, bool):
        return list(value)
    out = []
    for v in value:
        try:
            out.append(_scalar(src, name, v, elem, meta))
        except ConfigError:
            raise ConfigError(
                f"{src}: key '{name}' holds {shown(v)}; expected {kind}" + _ranged(meta)
                + _about(meta)
            ) from None
    return out


def _ranged(meta: Any) -> str:
    if meta.get("choices") is not None:
        return " among " + ", ".join(map(str, meta["choices"]))
    if meta.get("low") is not None:
        return f" in [{_num(meta['low'])}, {_num(meta['high'])}]"
    return ""


def _drawn(src: str | Path, name: str, raw: Any, meta: Any) -> tuple[float, float]:
    low, high, integer = meta["low"], meta["high"], meta["integer"]
    kind = "a whole number" if integer else "a number"
    allowed = f"{kind} or a [low, high] range within [{low:g}, {high:g}]"
    values = raw if isinstance(raw, list) else [raw]
    if len(values) not in (1, 2) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in values
    ):
        raise ConfigError(f"{src}: key '{name}' = {shown(raw)} is not valid; expected {allowed}")
    if integer and not all(float(v).is_integer() for v in values):
        raise ConfigError(f"{src}: key '{name}' = {shown(raw)} is not valid; expected {allowed}")
    lo, hi = float(values[0]), float(values[-1])
    if not (low <= lo <= high and low <= hi <= high):
        raise ConfigError(f"{src}: key '{name}' = {shown(raw)} is out of range; expected {allowed}")
    if lo > hi:
        raise ConfigError(f"{src}: key '{name}' = {shown(raw)} has low > high; expected {allowed}")
    return lo, hi


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _about(meta: Any) -> str:
    return f" ({meta['doc']})" if meta.get("doc") else ""


def _invalid(src: str | Path, name: str, value: Any, expected: str, meta: Any) -> ConfigError:
    return ConfigError(
        f"{src}: key '{name}' = {shown(value)} is not valid; expected {expected}" + _about(meta)
    )


def shown(value: Any, limit: int = 60) -> str:
    """``repr(value)`` for an error message, cut to ``limit`` characters."""
    text = reprlib.Repr(maxstring=limit, maxother=limit, maxlist=6, maxdict=6).repr(value)
    return text if len(text) <= limit + 10 else text[:limit] + "..."


def key_text(key: Any) -> str:
    """A key read from a file, quoted for a one-line message (odd ones as a cut repr)."""
    text = str(key)
    return f"'{text}'" if text.isprintable() and len(text) <= 60 else shown(text)


def unknown_key_error(path: str | Path, key: str, what: str, allowed: list[str]) -> ConfigError:
    """The error for a key that is not ``what`` (e.g. "a parameter of X"): did-you-mean, allowed."""
    close = difflib.get_close_matches(key.rsplit(".", 1)[-1], allowed, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return ConfigError(
        f"{path}: key {key_text(key)} is not {what}{hint}; allowed: {', '.join(allowed)}"
    )
