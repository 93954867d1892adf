"""Algorithms: a name -> the package that configures, trains and loads it.

Every algorithm is one package (``rlnav/algos/<name>/``, LeRobot's split: ``config.py`` the
recipe dataclass, ``model.py`` a builder that trains nothing, ``train.py`` the loop,
``policy.py`` the :class:`rlnav.agents.Policy` adapter and its loader) whose ``__init__``
exposes the plugin functions below. The CLI's ``--algo`` choices, the run schema's ``algo``
check, :func:`rlnav.runs.load_policy`, the row key of a table and the learning-curve reader all
ask this registry, so adding an algorithm is one package, one recipe file and one line:

- built in: :data:`BUILT_IN` below;
- installed: the Python entry point group ``rlnav.algos`` (``name = "package.module"``), seen
  by every process, the evaluation workers included;
- in one process (tests, notebooks): :func:`register_algo`.

A name read from a run's ``config.json`` must be registered one of these ways: loading a run
never imports a module that the run names. This module imports neither torch nor any algo
until one is asked for, so ``rlnav --help`` and the schema checks stay fast.

An algorithm package provides::

    load_config(path=None, overrides=None) -> recipe              (the recipe file, checked)
    config_class() -> type                                         (the recipe dataclass)
    default_out(backbone: str, cfg, seed: int) -> Path             (where ``--out`` defaults)
    train_run(backbone, seed, out, cfg, resume: bool, console) -> None  (the run folder)
    load_run(run: Path, record: dict) -> Policy                    (a finished run's policy)
    row_algo(record: dict) -> str                                  (its label in tables)

and optionally::

    row_fusion(record: dict) -> str        (the row's fusion label, when not the record's
                                            fusion/frames: PPO's recurrent runs are "lstm")

and, for folders that are not rlnav run folders (a ``lerobot-train`` checkpoint)::

    is_checkpoint(path: Path) -> bool
    load_checkpoint(path: Path) -> Policy
    checkpoint_key(path: Path, policy: Policy) -> PolicyKey
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
from pathlib import Path
from types import ModuleType

BUILT_IN = {
    "supervised": "rlnav.algos.supervised",
    "ppo": "rlnav.algos.ppo",
    "bc": "rlnav.algos.bc",
}
ENTRY_POINT_GROUP = "rlnav.algos"
REQUIRED = ("load_config", "config_class", "default_out", "train_run", "load_run", "row_algo")
_ADDED: dict[str, str] = {}


class AlgoError(KeyError):
    """An algorithm name that is not registered, or a package that lacks the plugin functions."""

    def __str__(self) -> str:
        return str(self.args[0])


def register_algo(name: str, module: str) -> None:
    """Make the algorithm package ``module`` (a dotted name) available as ``name`` in this
    process (an entry point does it for every process)."""
    if not name.replace("_", "").replace("-", "").isalnum() or name != name.lower():
        raise ValueError(f"algo name {name!r}: lower-case letters, digits, - and _ only")
    _ADDED[name] = module


@functools.cache
def _entry_points() -> dict[str, str]:
    # read once a process: every run record's check asks, and scanning the installed
    # distributions costs about 10 ms
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def algo_modules() -> dict[str, str]:
    """Every registered name -> its package (built-in first, then entry points, then added)."""
    return BUILT_IN | _entry_points() | _ADDED


def known_algos() -> tuple[str, ...]:
    """The registered algorithm names, built-in ones first."""
    return tuple(algo_modules())


def get_algo(name: str) -> ModuleType:
    """The package of a registered algorithm, checked to provide the plugin functions."""
    modules = algo_modules()
    if name not in modules:
        raise AlgoError(f"unknown algo {name!r}; known: {', '.join(modules)}")
    module = importlib.import_module(modules[name])
    missing = [f for f in REQUIRED if not callable(getattr(module, f, None))]
    if missing:
        raise AlgoError(
            f"algo {name!r} ({modules[name]}) lacks {', '.join(missing)}; see rlnav.algos.registry"
        )
    return module


def checkpoint_algo(path: Path) -> ModuleType | None:
    """The algorithm whose ``is_checkpoint`` claims ``path`` (a folder that is not an rlnav run
    folder, e.g. a ``lerobot-train`` checkpoint), or None."""
    for name in known_algos():
        algo = get_algo(name)
        if getattr(algo, "is_checkpoint", lambda _: False)(path):
            return algo
    return None
