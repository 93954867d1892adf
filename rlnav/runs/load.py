"""``load_policy(run_dir)``: any finished run as a :class:`rlnav.agents.Policy`, by its algo."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import torch

from rlnav.agents.base import Policy
from rlnav.perception.registry import (
    UntrustedBackboneError,
    names_from_files,
)
from rlnav.runs.schema import RunError, read_record

MAX_PARAMETERS = 400_000_000  # 1.6 GB of float32: far above any network rlnav trains


def probe_parameters(
    source: Path, backbone: str, height: int, width: int, build: Callable[[], torch.nn.Module]
) -> int:
    """The parameters of the network ``build`` makes, counted on torch's ``meta`` device (no
    memory): a backbone that cannot take ``height`` x ``width`` images is a RunError naming
    ``source``."""
    try:
        with torch.device("meta"):
            probe = build()
    except (RuntimeError, ValueError, TypeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RunError(
            f"{source}: {backbone} cannot be built for {height}x{width} images ({first[:100]})"
        ) from None
    return sum(p.numel() for p in probe.parameters())


def check_parameters(source: Path, what: str, n: int) -> None:
    """A RunError naming ``source`` when a network (``what``) would have more than
    :data:`MAX_PARAMETERS` parameters."""
    if n > MAX_PARAMETERS:
        raise RunError(
            f"{source}: {what} would have {n:,} parameters ({n * 4 / 2**30:.1f} GiB); "
            f"at most {MAX_PARAMETERS:,} are built"
        )


@contextlib.contextmanager
def backbones_named_by(config: Path) -> Iterator[None]:
    """Resolve backbone names read from ``config`` without importing code they name
    (:func:`rlnav.perception.registry.names_from_files`); a name that cannot be resolved is
    a RunError naming the file."""
    try:
        with names_from_files(config):
            yield
    except UntrustedBackboneError as exc:
        raise RunError(str(exc)) from None
    except KeyError as exc:
        raise RunError(f"{config}: {exc.args[0] if exc.args else exc}") from None


def load_policy(run: Path | str) -> Policy:
    """The policy of a finished run folder, whatever its algo (``supervised``, ``ppo``, ``bc``),
    or of a LeRobot ``rlnav_bc`` checkpoint folder (``.../pretrained_model``). Backbone names
    in its files are resolved without importing code they name (:func:`backbones_named_by`)."""
    run = Path(run)
    with backbones_named_by(run / "config.json"):
        return _load_policy(run)


def _load_policy(run: Path) -> Policy:
    from rlnav.algos.registry import checkpoint_algo, get_algo

    bare = checkpoint_algo(run)  # a folder that is not an rlnav run: a lerobot-train checkpoint
    if bare is not None:
        return bare.load_checkpoint(run)
    record = read_record(run)  # its algo is a registered one
    return get_algo(record["algo"]).load_run(run, record)
