"""``bc``: behaviour cloning of the expert with LeRobot (``rlnav_bc``), optionally DAgger.

The plugin functions of :mod:`rlnav.algos.registry`; the work is in ``config.py`` (the recipe),
``train.py`` (the loop), ``policy.py`` (a LeRobot checkpoint as a :class:`rlnav.agents.Policy`);
the network is the LeRobot plugin's (``rlnav.lerobot_policy``), so that ``lerobot-train`` trains
the same model.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console

    from rlnav.agents.base import Policy
    from rlnav.algos.bc.config import BCConfig
    from rlnav.eval.closed_loop import PolicyKey


def config_class() -> type:
    from rlnav.algos.bc.config import BCConfig

    return BCConfig


def load_config(
    path: Path | None = None, overrides: dict[str, Any] | None = None
) -> BCConfig:
    from rlnav.algos.bc.config import load_config as load

    return load(path, overrides)


def default_out(backbone: str, cfg: BCConfig, seed: int) -> Path:
    return Path(f"runs/bc/{backbone}-{cfg.backbone_mode}-seed{seed}")


def train_run(
    backbone: str, seed: int, out: Path, cfg: BCConfig, resume: bool, console: Console
) -> None:
    from rlnav.algos.bc.train import train_bc

    train_bc(backbone, seed, out, cfg, resume=resume, console=console)


def load_run(run: Path, record: dict[str, Any]) -> Policy:
    from rlnav.algos.bc.policy import load_bc_run

    return load_bc_run(run, record)


def row_algo(record: dict[str, Any]) -> str:
    return "bc+dagger" if record["recipe"].get("dagger_rounds") else "bc"


def is_checkpoint(path: Path) -> bool:
    """Whether ``path`` is a LeRobot ``pretrained_model`` folder of rlnav's ``rlnav_bc`` policy
    (from ``rlnav train --algo bc`` or the unmodified ``lerobot-train``). It reads one small
    JSON file and imports neither torch nor LeRobot: every run a command loads is asked."""
    from rlnav.core.files import read_json
    from rlnav.runs.schema import RunError

    config = Path(path) / "config.json"
    if not config.is_file():
        return False
    try:
        record = read_json(config, RunError, max_bytes=1 << 20)
    except RunError:
        return False  # read_record says what is wrong with it
    return isinstance(record, dict) and record.get("type") == "rlnav_bc"


def load_checkpoint(path: Path) -> Policy:
    from rlnav.algos.bc.policy import load_lerobot_policy

    return load_lerobot_policy(path)


def checkpoint_key(path: Path, policy: Policy) -> PolicyKey:
    from rlnav.algos.bc.policy import checkpoint_key as key

    return key(path, policy)  # type: ignore[arg-type]
