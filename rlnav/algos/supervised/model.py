"""A supervised run's network, built from its settings (it trains nothing)."""

from __future__ import annotations

from pathlib import Path

from rlnav.perception.fusion import FusedClassifier
from rlnav.perception.registry import (
    PrimitiveClassifier,
    build_classifier,
    get_backbone,
)
from rlnav.runs.load import check_parameters, probe_parameters

Classifier = PrimitiveClassifier | FusedClassifier


def build_model(
    backbone: str,
    features_dim: int,
    height: int,
    width: int,
    goal: bool = False,
    fusion: str = "none",
    frames: int = 1,
) -> Classifier:
    """A supervised run's network: the single-frame classifier, or with ``frames`` > 1 (or a
    fusion) a :class:`FusedClassifier` over the same backbone."""
    if frames == 1 and fusion == "none":
        return build_classifier(backbone, features_dim, height, width, goal=goal)
    net = get_backbone(backbone)(features_dim=features_dim, height=height, width=width)
    return FusedClassifier(net, fusion, frames, goal=goal)


def build_model_checked(
    source: Path,
    backbone: str,
    features_dim: int,
    height: int,
    width: int,
    goal: bool = False,
    fusion: str = "none",
    frames: int = 1,
) -> Classifier:
    """:func:`build_model` for settings read from ``source``, first built on torch's ``meta``
    device (no memory) so that a size too small for the backbone, or a network of more than
    :data:`MAX_PARAMETERS` parameters, is a one-line RunError instead of a torch error or an
    allocation of many gigabytes."""
    args = (backbone, features_dim, height, width, goal, fusion, frames)
    check_parameters(
        source,
        f"{backbone} at {height}x{width} with features_dim {features_dim}",
        probe_parameters(source, backbone, height, width, lambda: build_model(*args)),
    )
    return build_model(*args)
