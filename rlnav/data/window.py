"""One frame window for every algo: the last K observations, one env step apart.

A window of K frames ending at frame t of an episode holds frames t-K+1 .. t, oldest first. Where
the episode has fewer than K frames up to t, the missing ones are the episode's first frame,
marked in a pad mask. That is LeRobot's rule for ``delta_timestamps`` (indices are clamped to the
episode, ``*_is_pad`` says which were), and gymnasium's ``FrameStackObservation`` with
``padding_type="reset"`` (the history starts full of the reset observation), so the three ways
rlnav reads windows give the same arrays:

- supervised: :func:`dataset_windows` over a :class:`~rlnav.data.format.FrameDataset`, whose
  episodes are the collector's windows (``window`` id, ``step`` within it; the label is the
  newest frame's);
- BC: :func:`delta_timestamps` for ``LeRobotDataset`` over the demos' episodes;
- PPO: :func:`frame_history`, an observation wrapper keeping the history in the env's space.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FrameStackObservation

from rlnav.data.batch import IMAGE_FIELDS
from rlnav.data.format import DatasetError, FrameDataset

MAX_FRAMES = 16  # frames in a window, at most


def check_frames(frames: int) -> int:
    """``frames`` as an int, or a ValueError naming the allowed range."""
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer):
        raise ValueError(f"frames must be a whole number in [1, {MAX_FRAMES}], got {frames!r}")
    if not 1 <= frames <= MAX_FRAMES:
        raise ValueError(f"frames must be in [1, {MAX_FRAMES}], got {frames}")
    return int(frames)


def delta_indices(frames: int) -> list[int]:
    """Offsets of a window's frames from its newest, oldest first: ``[-(K-1), ..., 0]``
    (LeRobot's ``observation_delta_indices``)."""
    return list(range(-(check_frames(frames) - 1), 1))


def delta_timestamps(keys: Sequence[str], frames: int, fps: float) -> dict[str, list[float]]:
    """LeRobot's ``delta_timestamps`` for a window of ``frames`` over observation ``keys`` of a
    dataset recorded at ``fps`` decisions per second."""
    return {k: [d / fps for d in delta_indices(frames)] for k in keys}


def window_rows(rows: np.ndarray, starts: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The rows of the windows ending at dataset rows ``rows`` (n,) whose episodes start at rows
    ``starts`` (n,): ``(rows (n, K) int64, pad (n, K) bool)``, oldest first, clamped to the
    episode's first row where it has fewer frames (``pad`` True there)."""
    rows, starts = np.asarray(rows, np.int64), np.asarray(starts, np.int64)
    want = rows[:, None] + np.asarray(delta_indices(frames), np.int64)[None]
    pad = want < starts[:, None]
    return np.maximum(want, starts[:, None]), pad


def dataset_windows(
    ds: FrameDataset, rows: np.ndarray, frames: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`window_rows` for frames of a collected dataset, whose episodes are its windows:
    a frame's episode starts ``step`` rows before it. A DatasetError if the stored steps do not
    count up from 0 within a window (a dataset whose windows are not contiguous)."""
    rows = np.asarray(rows, np.int64)
    # only the rows asked for (a training batch), not the whole fields
    at = ds.take(rows, ("step", "window"))
    starts = rows - at["step"]
    if (starts < 0).any() or (ds.take(starts, ("window",))["window"] != at["window"]).any():
        raise DatasetError(f"{ds.root}: 'step' does not count frames within each 'window'")
    return window_rows(rows, starts, frames)


def take_windows(
    ds: FrameDataset, idx: np.ndarray, fields: Sequence[str], frames: int
) -> dict[str, np.ndarray]:
    """``ds.take(idx, fields)`` with each image field a window ending at the frame
    (n, K, ...); the other fields (label, costs, goal) are the newest frame's."""
    if frames == 1:
        return ds.take(idx, tuple(fields))
    images = tuple(f for f in fields if f in IMAGE_FIELDS)
    rows, _ = dataset_windows(ds, idx, frames)
    out = ds.take(idx, tuple(f for f in fields if f not in IMAGE_FIELDS))
    for f, a in ds.take(rows.ravel(), images).items():
        out[f] = a.reshape(len(idx), frames, *a.shape[1:])
    return out


def require_windows(ds: FrameDataset, frames: int, role: str) -> None:
    """A DatasetError unless the collector's windows hold at least ``frames`` frames (a shorter
    window would be padded at every frame: history that is not there)."""
    have = int(ds.meta.get("collect", {}).get("window", 1))
    if frames > 1 and have < frames:
        raise DatasetError(
            f"{ds.root}/meta.json: key 'collect.window' = {have}, but frames={frames} needs "
            f"windows of at least {frames} frames ({role}); collect with --window {frames}"
        )


def frame_history(env: gym.Env, frames: int) -> gym.Env:
    """``env`` observing its last ``frames`` observations, stacked on a new first axis of every
    key (oldest first), the history full of the reset observation at an episode's start."""
    return FrameStackObservation(env, check_frames(frames), padding_type="reset")
