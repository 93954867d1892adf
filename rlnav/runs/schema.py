"""One run-directory schema for every algo.

Every run folder holds ``config.json`` with at least::

    algo      a registered algo (rlnav.algos)   backbone  registered backbone name
    fusion    "none" (multi-frame fusions later) frames    observations per decision (1)
    seed      training seed                     recipe    the algo's settings, as used
    datasets  {role: {path, hash, frames}}      versions  python, torch, rlnav, ...
    git_commit  the checkout's commit or null   machine   core.torch_setup.machine_provenance()
    env       the NavEnv settings the policy acts in (image size, obs keys, task, goal)
    command   how to run it again               finished  true once the weights are final

and the weights as ``model.safetensors`` (tensors only: loading runs no pickled code); a BC run
keeps them in LeRobot's layout, ``pretrained_model/{config.json, model.safetensors, ...}``.
"""

from __future__ import annotations

import contextlib
import platform
import subprocess
from pathlib import Path
from typing import Any

from rlnav.core.files import read_json
from rlnav.core.json_values import is_finite
from rlnav.core.process_env import portable_math_requested

REQUIRED = ("algo", "backbone", "seed", "recipe")


class RunError(ValueError):
    """A run folder that cannot be used: missing, unfinished or corrupt (one-line message)."""


def git_commit(cwd: Path | None = None) -> str | None:
    """The commit of the git checkout around ``cwd`` (default: this package), or None."""
    where = cwd or Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def versions(more: tuple[str, ...] = ()) -> dict[str, str]:
    """Versions of Python and the libraries a result depends on (and of ``more``)."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for dist in ("rlnav", "torch", "numpy", "gymnasium", "stable-baselines3", "pymunk", *more):
        with contextlib.suppress(md.PackageNotFoundError):
            out[dist] = md.version(dist)
    return out


def base_record(
    algo: str,
    backbone: str,
    seed: int,
    recipe: dict[str, Any],
    machine: dict[str, Any],
    command: str,
    env: dict[str, Any],
    datasets: dict[str, Any] | None = None,
    fusion: str = "none",
    frames: int = 1,
) -> dict[str, Any]:
    """The fields every run's ``config.json`` starts with (see module doc)."""
    return {
        "algo": algo,
        "backbone": backbone,
        "fusion": fusion,
        "frames": frames,
        "seed": seed,
        "recipe": recipe,
        "datasets": datasets or {},
        "env": env,
        "versions": versions(),
        "git_commit": git_commit(),
        "machine": machine,
        "command": command,
        "finished": False,
    }


def read_record(run: Path, finished: bool = True) -> dict[str, Any]:
    """A run's ``config.json``, checked: a :class:`RunError` names the file and what is wrong."""
    run = Path(run)
    path = run / "config.json"
    if not run.is_dir():
        raise RunError(f"{run}: no such run folder")
    if not path.is_file():
        raise RunError(f"{path}: no such file; is {run} a run folder?")
    record = read_json(path, RunError, max_bytes=16 << 20)
    if not isinstance(record, dict):
        raise RunError(f"{path}: expected a JSON object")
    missing = [k for k in REQUIRED if k not in record]
    if missing:
        raise RunError(f"{path}: key(s) {', '.join(missing)} missing; is {run} an rlnav run?")
    kinds = {"backbone": str, "seed": int, "recipe": dict, "finished": bool, "machine": dict}
    for key, kind in kinds.items():
        value = record.get(key, kind())
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise RunError(f"{path}: key {key!r} must be {_KIND_NAMES[kind]}")
    for key in ("frames",):
        if key in record and not (
            isinstance(record[key], int) and not isinstance(record[key], bool)
        ):
            raise RunError(f"{path}: key {key!r} must be a whole number")
    recipe = record["recipe"]
    for key, default in (("fusion", "none"), ("frames", 1)):
        # the top-level copies label a run in tables; they must be what it was trained with
        if key in record and record[key] != recipe.get(key, default):
            raise RunError(
                f"{path}: key {key!r} = {record[key]!r} but the recipe trained with "
                f"{recipe.get(key, default)!r}"
            )
    from rlnav.algos.registry import known_algos

    if record["algo"] not in known_algos():
        raise RunError(
            f"{path}: key 'algo' = {record['algo']!r} is not known; expected one of "
            + ", ".join(known_algos())
        )
    if finished and not record.get("finished", False):
        raise RunError(f"{path}: the run has not finished (key 'finished' is false)")
    return record


_KIND_NAMES = {
    str: "a string",
    int: "a whole number",
    dict: "a JSON object",
    bool: "true or false",
}


def load_checkpoint(path: Path, keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """A resumable state rlnav wrote with ``torch.save`` (tensors, numbers, text), read with
    ``weights_only=True`` so that no pickled code runs; anything else (a planted pickle, a
    truncated file, a mapping without ``keys``) is a one-line :class:`RunError`."""
    import pickle

    import torch

    try:
        state = torch.load(path, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunError(
            f"{path}: not a checkpoint rlnav wrote ({first[:120]}); delete it to start over"
        ) from None
    missing = [k for k in keys if not isinstance(state, dict) or k not in state]
    if missing:
        raise RunError(f"{path}: key '{missing[0]}' missing; not a checkpoint rlnav wrote")
    return state


def load_weights(run: Path, name: str = "model.safetensors") -> dict[str, Any]:
    """A run's safetensors weights; a truncated or corrupt file is a :class:`RunError`."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(run) / name
    if not path.is_file():
        raise RunError(f"{path}: no such file (weights expected)")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise RunError(f"{path}: not a readable safetensors file ({exc})") from None
    check_finite(path, tensors.items())
    return tensors


def check_finite(path: Path, tensors: Any) -> None:
    """A RunError naming ``path`` and the tensor if any of ``tensors`` ((name, tensor) pairs)
    holds NaN or inf: such weights give NaN logits, whose argmax flies one primitive forever."""
    import torch

    for key, t in tensors:
        if torch.is_floating_point(t) and not bool(torch.isfinite(t).all()):
            raise RunError(f"{path}: tensor {key!r} holds NaN or inf; the weights are unusable")


def finished_before(
    out: Path, algo: str, backbone: str, seed: int, recipe: dict[str, Any], resume: bool
) -> bool:
    """Whether a run folder ``out`` already holds this run, finished (True: nothing to do).

    An existing run is continued (or, finished, left as it is) only with ``resume`` and only as
    the same algo, backbone, seed and settings; anything else is a :class:`RunError` naming what
    differs.
    """
    out = Path(out)
    if not (out / "config.json").exists():
        return False
    if not resume:
        raise RunError(f"{out}: a run is already there; use --resume or another --out")
    old = read_record(out, finished=False)
    # checked for finished runs too: "already finished" must not stand for a run of other settings
    if old["algo"] != algo or old["backbone"] != backbone or old["seed"] != seed:
        raise RunError(
            f"{out}: holds a {old['algo']} {old['backbone']} seed {old['seed']} run; "
            "--resume must continue the same algo, backbone and seed"
        )
    if old["recipe"] != recipe:
        changed = sorted(k for k, v in recipe.items() if old["recipe"].get(k) != v)
        raise RunError(f"{out}: --resume with other settings ({', '.join(changed)})")
    if recipe.get("reproducible"):
        # Runs recorded before rlnav.core.portable_math existed carry no flag: MKL's vector math.
        was = bool((old.get("machine") or {}).get("portable_math", False))
        if was != portable_math_requested():
            raise RunError(
                f"{out}: trained with "
                + (
                    "rlnav.core.portable_math"
                    if was
                    else "MKL's vector math (RLNAV_PORTABLE_MATH=0)"
                )
                + ", this process uses the other; --resume would mix them: use another --out or "
                + ("unset RLNAV_PORTABLE_MATH" if was else "set RLNAV_PORTABLE_MATH=0")
            )
    return bool(old.get("finished"))


# What a column of an evaluation row (a resumable state's history) may hold.
ROW_KINDS: dict[str, tuple[str, Any]] = {
    "count": ("a whole number >= 0", lambda v: isinstance(v, int) and v >= 0),
    "fraction": ("a number in [0, 1]", lambda v: is_finite(v) and 0.0 <= v <= 1.0),
    "nonnegative": ("a number >= 0", lambda v: is_finite(v) and v >= 0.0),
    "real": ("a number (or NaN)", lambda v: isinstance(v, int | float)),
}




def check_row(path: Path, key: str, row: Any, columns: dict[str, str]) -> None:
    """A RunError naming ``path`` and ``key`` unless ``row`` is an object with exactly
    ``columns`` (name -> a :data:`ROW_KINDS` kind), each value of its kind."""
    if not isinstance(row, dict) or set(row) != set(columns):
        got = sorted(row) if isinstance(row, dict) else type(row).__name__
        raise RunError(f"{path}: key {key!r} must be an evaluation row {sorted(columns)}: {got}")
    for name, kind in columns.items():
        text, ok = ROW_KINDS[kind]
        value = row[name]
        if isinstance(value, bool) or not ok(value):
            raise RunError(f"{path}: key '{key}.{name}' = {value!r}; expected {text}")
