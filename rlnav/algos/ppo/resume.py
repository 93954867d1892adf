"""Exact ``--resume`` of a PPO run: the state SB3 continues a rollout from, saved and restored.

SB3 saves weights and optimiser, not what the next rollout starts from: where every training env
is in its episode, the observation the next action is chosen on, the recurrent state and the
random generators. At every evaluation a run saves all of it beside its weights, so a resumed
run continues to the same weights and learning curve as one that was never stopped:

- each training env's episode (:class:`EpisodeReplay`, the outermost wrapper of every env): the
  generator state its reset started from (or the seed it was given) and the actions flown since.
  A resume resets to the same world and start and flies the actions again through the whole
  wrapper stack, so Monitor's episode sums and the frame history come back too (the physics is
  deterministic: the replayed observation must equal the saved one, or the resume is refused);
- SB3's ``_last_obs``, ``_last_episode_starts``, RecurrentPPO's ``_last_lstm_states``, the
  episode-info buffers and the update count;
- torch's, NumPy's and Python's global generators.

Tensors go to ``rollout.safetensors`` and the rest to ``rollout.json``: nothing is unpickled.
"""

from __future__ import annotations

import json
import random
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecTransposeImage

from rlnav.core.files import atomic_write, read_json, replacing
from rlnav.core.json_values import is_finite, is_whole
from rlnav.runs.schema import RunError

TENSORS = "rollout.safetensors"
RECORD = "rollout.json"


class EpisodeReplay(gym.Wrapper):
    """Records how the current episode began and the actions flown since, and replays them."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._start: dict[str, Any] = {}
        self._actions: list[int] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        start: dict[str, Any] = {"options": dict(options or {})}
        if seed is not None:
            start["seed"] = int(seed)
        else:  # a reset without a seed draws from the env's generator where it stands
            start["rng"] = self.env.unwrapped.np_random.bit_generator.state
        out = self.env.reset(seed=seed, options=options)
        self._start, self._actions = start, []
        return out

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        self._actions.append(int(action))
        return out

    def episode(self) -> dict[str, Any]:
        """The current episode as JSON-able data: ``{"start": ..., "actions": [...]}``."""
        return {"start": self._start, "actions": list(self._actions)}

    def replay(self, episode: dict[str, Any]) -> Any:
        """Reset as ``episode`` began and fly its actions; returns the last observation, or
        None if the episode ended before its last action (then it is not the saved one)."""
        start = episode["start"]
        if "seed" in start:
            obs, _ = self.reset(seed=int(start["seed"]), options=start["options"])
        else:
            self.env.unwrapped.np_random.bit_generator.state = start["rng"]
            obs, _ = self.reset(options=start["options"])
        for action in episode["actions"]:
            obs, _, terminated, truncated, _ = self.step(action)
            if terminated or truncated:
                return None
        return obs


def save_rollout_state(model: BaseAlgorithm, venv: VecEnv, folder: Path) -> None:
    """Write what ``model`` continues its next rollout from into ``folder`` (module doc)."""
    obs = model._last_obs
    assert isinstance(obs, dict), "rlnav's PPO observations are dicts"
    tensors = {f"obs.{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in obs.items()}
    starts = np.asarray(model._last_episode_starts, bool)
    tensors["episode_starts"] = torch.from_numpy(starts.astype(np.uint8))
    tensors["torch_rng"] = torch.get_rng_state()
    lstm = getattr(model, "_last_lstm_states", None)
    if lstm is not None:
        for part in ("pi", "vf"):
            for name, t in zip(("h", "c"), getattr(lstm, part), strict=True):
                tensors[f"lstm.{part}.{name}"] = t.detach().clone().contiguous()
    # SB3's rollout buffers shuffle with NumPy's legacy global generator
    kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002
    version, mt, py_gauss = random.getstate()
    record = {
        "envs": venv.env_method("episode"),
        "numpy_rng": [kind, np.asarray(keys).tolist(), int(pos), int(has_gauss), float(gauss)],
        "python_rng": [version, list(mt), py_gauss],
        "ep_info_buffer": [_plain(e) for e in model.ep_info_buffer or ()],
        "ep_success_buffer": [bool(s) for s in model.ep_success_buffer or ()],
        "n_updates": int(getattr(model, "_n_updates", 0)),
        # each array's axes from the outermost in memory: SB3's image transpose leaves a
        # channels-last view, and a convolution rounds otherwise on a contiguous copy
        "obs_axes_order": {k: _axes_order(np.asarray(v)) for k, v in obs.items()},
    }
    with replacing(folder / TENSORS) as tmp:
        save_file(tensors, str(tmp))
    atomic_write(folder / RECORD, json.dumps(record).encode())


def restore_rollout_state(
    model: BaseAlgorithm, venv: VecEnv, folder: Path, frozen_history: np.ndarray | None = None
) -> None:
    """Put ``model`` and its envs where :func:`save_rollout_state` found them. ``frozen_history``
    is a :class:`~rlnav.algos.ppo.model.FrozenFeatures` window buffer to refill from the saved
    observation. A RunError naming the folder if the files are missing or do not fit."""
    try:
        tensors = load_file(str(folder / TENSORS))
    except (OSError, ValueError, SafetensorError) as exc:
        raise RunError(f"{folder}: the saved rollout state does not read back ({exc})") from None
    record = read_json(folder / RECORD, RunError, max_bytes=64 << 20)
    _check_record(folder / RECORD, record, tensors)
    try:
        _restore(model, venv, folder, frozen_history, tensors, record)
    except RunError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise RunError(
            f"{folder}: the saved rollout state does not fit this run ({type(exc).__name__}: "
            f"{str(exc)[:120]}); start it again without --resume"
        ) from None


_RECORD_KEYS = {
    "envs": list,
    "numpy_rng": list,
    "python_rng": list,
    "ep_info_buffer": list,
    "ep_success_buffer": list,
    "n_updates": int,
}


def _check_record(path: Path, record: Any, tensors: dict[str, torch.Tensor]) -> None:
    """One-line RunErrors for a rollout record of the wrong shape (before anything is set)."""
    if not isinstance(record, dict):
        raise RunError(f"{path}: expected a JSON object")
    for key, kind in _RECORD_KEYS.items():
        if not isinstance(record.get(key), kind) or isinstance(record.get(key), bool):
            raise RunError(f"{path}: key {key!r} must be a {kind.__name__}")
    if not (_is_numpy_state(record["numpy_rng"]) and _is_python_state(record["python_rng"])):
        raise RunError(f"{path}: keys 'numpy_rng' and 'python_rng' are not generator states")
    for key in ("episode_starts", "torch_rng"):
        if key not in tensors:
            raise RunError(f"{path.parent / TENSORS}: tensor {key!r} missing")
    for i, info in enumerate(record["ep_info_buffer"]):  # SB3 averages r, l, t when it logs
        if not (
            isinstance(info, dict)
            and {"r", "l", "t"} <= set(info)
            and is_finite(info["r"])
            and is_whole(info["l"], 0, 2**62)
            and is_finite(info["t"])
            and info["t"] >= 0
            and all(isinstance(v, bool) for k, v in info.items() if k not in ("r", "l", "t"))
        ):
            raise RunError(f"{path}: key 'ep_info_buffer.{i}' is not an episode's r, l, t")
    successes = record["ep_success_buffer"]
    if not all(isinstance(v, bool) for v in successes):
        raise RunError(f"{path}: key 'ep_success_buffer' must hold true or false")
    # SB3 fills both buffers at the same episode ends (Monitor records is_success too)
    flags = [info.get("is_success") for info in record["ep_info_buffer"]]
    if all(f is not None for f in flags) and flags != successes:
        raise RunError(f"{path}: keys 'ep_info_buffer' and 'ep_success_buffer' disagree")
    orders = record.get("obs_axes_order", {})
    observed = {k[4:]: t.ndim for k, t in tensors.items() if k.startswith("obs.")}
    if (
        not isinstance(orders, dict)
        or not set(orders) <= set(observed)
        or not all(
            isinstance(v, list)
            and all(is_whole(a, 0, 64) for a in v)
            and sorted(v) == list(range(observed[k]))
            for k, v in orders.items()
        )
    ):
        raise RunError(f"{path}: key 'obs_axes_order' must give each observation's axes")


def _is_numpy_state(v: Any) -> bool:
    """NumPy's legacy ``get_state()`` as JSON: MT19937, 624 words, position, cached Gaussian."""
    return (
        isinstance(v, list)
        and len(v) == 5
        and v[0] == "MT19937"
        and isinstance(v[1], list)
        and len(v[1]) == 624
        and all(is_whole(w, 0, 2**32 - 1) for w in v[1])
        and is_whole(v[2], 0, 624)
        and is_whole(v[3], 0, 1)
        and isinstance(v[4], float)
    )


def _is_python_state(v: Any) -> bool:
    """``random.getstate()`` as JSON: version 3, 625 words, the cached Gaussian or null."""
    return (
        isinstance(v, list)
        and len(v) == 3
        and v[0] == 3
        and isinstance(v[1], list)
        and len(v[1]) == 625
        and all(is_whole(w, 0, 2**32 - 1) for w in v[1])
        and (v[2] is None or isinstance(v[2], float))
    )


def _restore(
    model: BaseAlgorithm,
    venv: VecEnv,
    folder: Path,
    frozen_history: np.ndarray | None,
    tensors: dict[str, torch.Tensor],
    record: dict[str, Any],
) -> None:
    obs = {k[4:]: t.numpy() for k, t in tensors.items() if k.startswith("obs.")}
    if len(record["envs"]) != venv.num_envs:
        raise RunError(
            f"{folder}/{RECORD}: {len(record['envs'])} envs saved, the run has {venv.num_envs}"
        )
    seen = model.get_env()  # SB3 may have wrapped the envs to give images channels first
    for i, episode in enumerate(record["envs"]):
        (got,) = venv.env_method("replay", episode, indices=[i])
        if got is not None and isinstance(seen, VecTransposeImage):
            batch = seen.transpose_observations({k: v[None] for k, v in got.items()})
            assert isinstance(batch, dict)
            got = {k: v[0] for k, v in batch.items()}
        if got is None or (
            frozen_history is None and not all(np.array_equal(got[k], obs[k][i]) for k in obs)
        ):
            raise RunError(
                f"{folder}: env {i} did not come back to its saved observation, so this run "
                "cannot continue exactly; start it again without --resume"
            )
    orders = record.get("obs_axes_order", {})  # absent in checkpoints of older rlnav versions
    model._last_obs = {k: _in_axes_order(v, orders.get(k)) for k, v in obs.items()}
    model._last_episode_starts = tensors["episode_starts"].numpy().astype(bool)
    if frozen_history is not None and obs["features"].ndim == 3:
        frozen_history[:] = obs["features"]
    if "lstm.pi.h" in tensors:
        from sb3_contrib.common.recurrent.type_aliases import RNNStates

        model._last_lstm_states = RNNStates(  # type: ignore[attr-defined]
            (tensors["lstm.pi.h"], tensors["lstm.pi.c"]),
            (tensors["lstm.vf.h"], tensors["lstm.vf.c"]),
        )
    size = model._stats_window_size
    model.ep_info_buffer = deque(record["ep_info_buffer"], maxlen=size)
    model.ep_success_buffer = deque(record["ep_success_buffer"], maxlen=size)
    model._n_updates = int(record["n_updates"])
    kind, keys, pos, has_gauss, gauss = record["numpy_rng"]
    np.random.set_state((kind, np.asarray(keys, np.uint32), pos, has_gauss, gauss))  # noqa: NPY002
    version, mt, py_gauss = record["python_rng"]
    random.setstate((version, tuple(mt), py_gauss))
    torch.set_rng_state(tensors["torch_rng"])


def _axes_order(a: np.ndarray) -> list[int]:
    """``a``'s axes sorted from the largest stride to the smallest (its memory order)."""
    return [int(i) for i in np.argsort([-s for s in a.strides], kind="stable")]


def _in_axes_order(a: np.ndarray, order: list[int] | None) -> np.ndarray:
    """``a`` (the same values) laid out in memory in axes ``order`` (:func:`_axes_order`)."""
    if order is None or sorted(order) != list(range(a.ndim)) or order == list(range(a.ndim)):
        return a
    return np.ascontiguousarray(a.transpose(order)).transpose(np.argsort(order))


def _plain(info: dict[str, Any]) -> dict[str, Any]:
    """Monitor's episode info with NumPy scalars as Python ones (JSON)."""
    return {k: v.item() if isinstance(v, np.generic) else v for k, v in info.items()}
