"""``load_policy(run_dir)``: any finished run as a :class:`rlnav.agents.Policy`, by its algo."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import torch

from rlnav.agents.base import Policy
from rlnav.perception.registry import (
    UntrustedBackboneError,
    names_from_files,
)
from rlnav.runs.schema import RunError, load_weights, read_record

MAX_PARAMETERS = 400_000_000  # 1.6 GB of float32: far above any network rlnav trains


def probe_parameters(
    source: Path, backbone: str, height: int, width: int, build: Callable[[], torch.nn.Module]
) -> int:
    """The parameters of the network ``build`` makes, counted on torch's ``meta`` device (no
    memory): a backbone that cannot take ``height`` x ``width`` images is a RunError naming
    ``source``. A network that loads weights as it is built (a frozen backbone) loads them into
    meta tensors here, a no-op torch warns of once per tensor; the count does not need them."""
    try:
        with torch.device("meta"), warnings.catch_warnings():
            warnings.filterwarnings("ignore", r".*to a meta parameter", UserWarning)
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


def start_weights(
    init_from: str,
    backbone: str,
    features_dim: int,
    image_size: tuple[int, int] | list[int] | None,
) -> dict[str, torch.Tensor]:
    """The backbone weights a run starts from (``init_from``, for ``finetune`` and ``frozen``):
    the ``backbone.*`` tensors of a finished supervised run's ``model.safetensors`` (finite,
    no pickles), after the run schema's checks and these: the same backbone, feature size and
    image size (``None``: not checked). Supervised, PPO and BC runs, and the ``rlnav_bc``
    LeRobot policy that ``lerobot-train`` builds, all start this way; a :class:`RunError`
    (a ValueError, as LeRobot's factories expect) says ``init_from=RUN: what does not fit``."""
    run = Path(init_from)
    try:
        record = read_record(run)
    except RunError as exc:
        raise RunError(f"init_from={run}: {exc}") from None
    if record["algo"] != "supervised":
        raise RunError(f"init_from={run}: a {record['algo']} run, not a finished supervised one")
    if record["backbone"] != backbone:
        raise RunError(
            f"init_from={run}: it trained backbone {record['backbone']!r}, not {backbone!r}"
        )
    dim = record["recipe"].get("features_dim")
    if dim != features_dim:
        raise RunError(f"init_from={run}: features_dim {dim}; set features_dim={dim}")
    size = record.get("image_size")
    if image_size is not None and (not isinstance(size, list) or size != list(image_size)):
        raise RunError(
            f"init_from={run}: image_size {size}, the new run's images are "
            f"{list(image_size)}"
        )
    tensors = load_weights(run)
    state = {k.removeprefix("backbone."): v for k, v in tensors.items() if k[:9] == "backbone."}
    if not state:
        raise RunError(f"{run / 'model.safetensors'}: no backbone.* tensors to start from")
    return state
