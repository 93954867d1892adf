"""Policies: the :class:`Policy` protocol, its adapters for trained networks, the reference
policies and the privileged expert."""

from rlnav.agents.base import PRIVILEGED_KEY, Policy
from rlnav.agents.expert import Expert, ExpertParams
from rlnav.agents.reference import RandomPolicy, RouteFollower, StraightPolicy

REFERENCE_NAMES = ("random", "straight", "route-follower", "expert")


def reference_policy(name: str, n_actions: int = 5) -> Policy:
    """A policy that needs no run directory: random, straight, route-follower or expert."""
    if name == "random":
        return RandomPolicy(n_actions)
    if name == "straight":
        return StraightPolicy(n_actions)
    if name == "route-follower":
        return RouteFollower()
    if name == "expert":
        return Expert()
    raise KeyError(f"no reference policy {name!r}; known: {', '.join(REFERENCE_NAMES)}")


__all__ = [
    "PRIVILEGED_KEY",
    "REFERENCE_NAMES",
    "Expert",
    "ExpertParams",
    "Policy",
    "RandomPolicy",
    "RouteFollower",
    "StraightPolicy",
    "reference_policy",
]
