"""The frames before a collision: a failed episode flown again, its last decisions drawn.

Closed-loop episodes are deterministic (the policy's actions depend only on the episode's world
and start seeds), so a stored collision can be flown again exactly: :func:`fly_again` records
every frame the camera rendered (RGB and the true depth) and every primitive chosen, and checks
that the flight retraces the stored trajectory. :func:`crash_figure` draws the last decisions
before the contact: the RGB with the primitive chosen from it, the true depth and, for a policy
whose perception predicts depth (a two-stage backbone, under any algo), the depth it
predicted; then the frame at the contact and the flight from above.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.agents.base import Policy
from rlnav.eval.closed_loop import EpisodeRecord, EvalSpec, env_for, run_episode
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.viz import depth_image, save_figure

SHOWN = 4  # decisions before the contact
DEPTH_SHOWN_M = 5.0  # depth drawn from near (bright) to this far (dark): the metres that matter


@dataclass(frozen=True)
class Flight:
    """An episode flown again, the frame after the reset and after each of its T decisions:
    ``rgb`` (T+1, h, w, 3) at the env's ``render_size``, ``depth`` (T+1, H, W) m and ``seen``
    (T+1, H, W, 3), the camera's own RGB (what an RGB policy read; black for one that reads
    depth only); ``actions`` (T,); the top view at the end; ``retraced``: the flight followed
    the stored trajectory to the millimetre."""

    rgb: np.ndarray
    depth: np.ndarray
    seen: np.ndarray
    actions: list[int]
    topdown: np.ndarray
    retraced: bool


class _Recording:
    """A policy whose chosen primitives are kept."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.privileged = policy.privileged
        self.obs_keys = policy.obs_keys
        self.actions: list[int] = []

    def reset(self, seed: int | None = None) -> None:
        self.actions.clear()
        self.policy.reset(seed)

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        action = int(self.policy.act(obs, info))
        self.actions.append(action)
        return action


def fly_again(policy: Policy, record: EpisodeRecord) -> Flight:
    """``record``'s episode flown again by ``policy`` (the policy that flew it)."""
    spec = EvalSpec(record.family, record.task, record.split)  # the env; seeds come from record
    env = env_for(policy, spec)
    rgb: list[np.ndarray] = []
    depth: list[np.ndarray] = []
    seen: list[np.ndarray] = []

    def capture(e: Any) -> None:
        rgb.append(e.view("camera"))  # rendered in colour even for a depth-only policy
        depth.append(e.frame.depth.copy())
        seen.append(e.frame.rgb.copy())

    recording = _Recording(policy)
    _, _, _, trajectory = run_episode(
        env, recording, record.world_seed, record.start_seed, on_step=capture  # type: ignore[arg-type]
    )
    topdown = env.view("topdown")
    env.close()
    return Flight(
        np.stack(rgb), np.stack(depth), np.stack(seen), list(recording.actions), topdown,
        trajectory == record.trajectory,
    )


def policy_backbone(policy: Policy) -> Any:
    """The perception backbone a policy runs, where it has one: a supervised run's model's, a
    PPO run's frozen backbone or its features extractor's, a BC run's LeRobot policy's; None
    for the reference policies."""
    model = getattr(policy, "model", None)  # supervised
    inner = getattr(policy, "policy", None)  # SB3's actor-critic or LeRobot's policy
    candidates = [
        getattr(model, "backbone", None),
        getattr(policy, "frozen", None),
        getattr(getattr(inner, "pi_features_extractor", None), "backbone", None),
        getattr(inner, "backbone", None),
    ]
    return next((b for b in candidates if b is not None), None)


def predicted_depth(policy: Policy, rgb: np.ndarray) -> np.ndarray | None:
    """The depth (H, W) m a policy's perception predicts from ``rgb``, where it predicts one
    (a two-stage backbone, in a supervised, PPO or BC run); None otherwise."""
    backbone = policy_backbone(policy)
    if not hasattr(backbone, "predict_geometry"):
        return None
    import torch

    from rlnav.data.batch import obs_to_tensors

    with torch.inference_mode():
        batch = obs_to_tensors({"rgb": rgb[None]})
        depth, _ = backbone.predict_geometry(batch["rgb"])
    return depth[0].numpy()


def crash_figure(policy: Policy, record: EpisodeRecord, flight: Flight, path: Path,
                 title: str) -> Path:
    """The last :data:`SHOWN` decisions of ``flight`` before the contact (see module doc)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = DEFAULT_PRIMITIVES.names
    steps = list(range(max(0, len(flight.actions) - SHOWN), len(flight.actions)))
    predicted = [predicted_depth(policy, flight.seen[t]) for t in steps]
    rows = 3 if any(p is not None for p in predicted) else 2
    cols = len(steps) + 2
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 1.9 * rows + 0.6), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for c, t in enumerate(steps):
        axes[0][c].imshow(flight.rgb[t])
        axes[0][c].set_title(f"decision {t}: {names[flight.actions[t]]}", fontsize=7)
        axes[1][c].imshow(depth_image(flight.depth[t], DEPTH_SHOWN_M))
        axes[1][c].set_title("true depth", fontsize=7)
        guess = predicted[c]
        if rows == 3 and guess is not None:
            axes[2][c].imshow(depth_image(guess, DEPTH_SHOWN_M))
            axes[2][c].set_title("predicted depth", fontsize=7)
    last = len(steps)
    axes[0][last].imshow(flight.rgb[-1])
    axes[0][last].set_title("at the contact", fontsize=7)
    axes[1][last].imshow(depth_image(flight.depth[-1], DEPTH_SHOWN_M))
    top = fig.add_subplot(1, cols, cols)
    top.imshow(flight.topdown)
    top.set_axis_off()
    top.set_title("from above", fontsize=7)
    note = "" if flight.retraced else " (the flight did NOT retrace the stored one)"
    fig.suptitle(
        f"{title}: {record.family} world {record.world_seed}, start {record.start_seed}, "
        f"collided at route progress {record.route_progress:.2f}{note}", fontsize=8,
    )
    fig.tight_layout()
    return save_figure(fig, path)
