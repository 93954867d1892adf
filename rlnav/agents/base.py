"""The one interface every policy in rlnav has, learned or not.

A policy maps an observation (the env's, as a dict of arrays) and the step's ``info`` to a
primitive index. Privileged policies (the expert, the route follower) find the map and the route
in ``info["privileged"]`` (:class:`rlnav.sim.env.PrivilegedView`), which only the evaluator adds and
only for them; a camera policy never sees it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

PRIVILEGED_KEY = "privileged"


@runtime_checkable
class Policy(Protocol):
    """What ``rlnav eval`` flies.

    Attributes:
        name: a short label for tables. obs_keys: the observation keys it reads (empty for a
        privileged or blind policy). n_obs_steps: how many recent observations it keeps (1: the
        newest only). privileged: it reads ``info["privileged"]`` instead of the camera.
    """

    name: str
    obs_keys: tuple[str, ...]
    n_obs_steps: int
    privileged: bool

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (history, recurrent state) and reseed any randomness."""
        ...

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        """The primitive index to fly for this observation."""
        ...
