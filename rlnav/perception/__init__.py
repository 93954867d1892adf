"""Perception: the paper's two-stage networks, direct-RGB baselines and the backbone registry.

Torch modules only; nothing here imports an algo. See docs/design.md, "Perception and supervised
training".
"""

from rlnav.perception.registry import Backbone, get_backbone, known_backbones, register_backbone

__all__ = ["Backbone", "get_backbone", "known_backbones", "register_backbone"]
