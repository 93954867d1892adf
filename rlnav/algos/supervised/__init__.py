"""``supervised``: the paper's recipe, a classifier trained on cost-labelled frames.

The plugin functions of :mod:`rlnav.algos.registry`; the work is in ``config.py`` (the recipe),
``model.py`` (the network), ``train.py`` (the loop), ``resume.py`` (the checkpoint's checks) and
``policy.py`` (the classifier as a :class:`rlnav.agents.Policy`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console

    from rlnav.agents.base import Policy
    from rlnav.algos.supervised.config import SupervisedConfig


def config_class() -> type:
    from rlnav.algos.supervised.config import SupervisedConfig

    return SupervisedConfig


def load_config(
    path: Path | None = None, overrides: dict[str, Any] | None = None
) -> SupervisedConfig:
    from rlnav.algos.supervised.config import load_config as load

    return load(path, overrides)


def default_out(backbone: str, cfg: SupervisedConfig, seed: int) -> Path:
    return Path(f"runs/supervised/{backbone}-seed{seed}")


def train_run(
    backbone: str, seed: int, out: Path, cfg: SupervisedConfig, resume: bool, console: Console
) -> None:
    from rlnav.algos.supervised.train import train_supervised

    train_supervised(backbone, seed, out, cfg, resume=resume, console=console)


def load_run(run: Path, record: dict[str, Any]) -> Policy:
    from rlnav.algos.supervised.policy import ClassifierPolicy, load_classifier

    model, record = load_classifier(run)
    return ClassifierPolicy(model, record, name=f"supervised {record['backbone']}")


def row_algo(record: dict[str, Any]) -> str:
    # a classifier that reads the goal learned the route task's label: another policy
    return "supervised+goal" if record["recipe"].get("goal") else "supervised"
