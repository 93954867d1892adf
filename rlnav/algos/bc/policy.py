"""A LeRobot ``rlnav_bc`` policy (rlnav's BC runs, or a ``lerobot-train`` checkpoint) as a
:class:`rlnav.agents.Policy`.

Env observations become a LeRobot batch exactly as the training frames did (rgb (1, 3, H, W) in
[0, 1], goal (1, 2), depth and normals channels-last), pass the checkpoint's own preprocessor and
the policy's ``select_action``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from rlnav.eval.closed_loop import PolicyKey
from rlnav.lerobot_policy.configuration_rlnav_bc import FEATURE_OF
from rlnav.runs.schema import RunError


def lerobot_batch(obs: dict[str, np.ndarray], keys: tuple[str, ...]) -> dict[str, Tensor]:
    """A batch of env observations (B, H, W, C) -> LeRobot features (the demos' layout)."""
    out: dict[str, Tensor] = {}
    for key in keys:
        arr = np.asarray(obs[key])
        if key == "rgb":
            out[FEATURE_OF[key]] = torch.from_numpy(arr).permute(0, 3, 1, 2).float() / 255.0
        elif key in ("depth", "map"):
            out[FEATURE_OF[key]] = torch.from_numpy(
                np.ascontiguousarray(arr, np.float32).reshape(*arr.shape[:3], 1)
            )
        else:
            out[FEATURE_OF[key]] = torch.from_numpy(np.ascontiguousarray(arr, np.float32))
    return out


class LeRobotPolicy:
    """argmax of an ``rlnav_bc`` policy's logits on the newest observation (and, for a
    multi-frame policy, the kept features of the episode's earlier ones)."""

    privileged = False

    def __init__(self, policy: Any, preprocessor: Any, name: str) -> None:
        self.policy = policy.eval()
        self.preprocessor = preprocessor
        self.name = name
        self.n_obs_steps = int(policy.config.n_obs_steps)
        keys = tuple(policy.backbone.obs_keys) + (("goal",) if policy.use_goal else ())
        self.obs_keys: tuple[str, ...] = keys
        self.image_size = (policy.backbone.height, policy.backbone.width)

    def reset(self, seed: int | None = None) -> None:
        self.policy.reset()

    def logits(self, obs: dict[str, Any]) -> Tensor:
        """Logits (1, P) for one observation."""
        batch = lerobot_batch({k: np.asarray(obs[k])[None] for k in self.obs_keys}, self.obs_keys)
        with torch.inference_mode():
            return self.policy.step_logits(self.preprocessor(batch))

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        return int(self.logits(obs).argmax(1)[0])


def load_lerobot_policy(path: Path, name: str = "") -> LeRobotPolicy:
    """A LeRobot ``pretrained_model`` folder (``config.json`` of type ``rlnav_bc``,
    ``model.safetensors``, processor files) as a policy; safetensors only, no pickles, and no
    processor step that names a class (``rlnav.lerobot_policy.trusted_files``), so that nothing
    a file names is imported."""
    from draccus.utils import ParsingError
    from lerobot.policies.factory import make_pre_post_processors
    from safetensors import SafetensorError

    from rlnav.lerobot_policy import RlnavBCConfig
    from rlnav.lerobot_policy.modeling_rlnav_bc import RlnavBCPolicy, image_hw
    from rlnav.lerobot_policy.trusted_files import check_pretrained_folder
    from rlnav.runs.load import check_parameters, probe_parameters
    from rlnav.runs.schema import RunError, check_finite

    path = Path(path)
    check_pretrained_folder(path)
    unreadable = (
        OSError,
        ValueError,
        RuntimeError,
        KeyError,
        TypeError,
        IndexError,
        AssertionError,
        SafetensorError,
        ParsingError,
    )  # draccus, LeRobot and torch raise these on a file they cannot use

    def refused(exc: Exception, where: Path) -> RunError:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return RunError(f"{where}: not a loadable rlnav_bc checkpoint ({first[:160]})")

    try:
        config = RlnavBCConfig.from_pretrained(path)
        h, w = image_hw(config)
    except unreadable as exc:
        raise refused(exc, path / "config.json") from None
    if not all(isinstance(v, int) and 8 <= v <= 1024 for v in (h, w)):
        raise RunError(f"{path / 'config.json'}: image size {h!r}x{w!r}; expected 8..1024 pixels")
    # a checkpoint's own weights are loaded, never its init_from run's (which may be gone)
    config.pretrained_path = path
    # counted on the meta device first: a huge features_dim is refused before memory is taken
    n = probe_parameters(path / "config.json", config.backbone, h, w, lambda: RlnavBCPolicy(config))
    check_parameters(path / "config.json", f"rlnav_bc {config.backbone} at {h}x{w}", n)
    try:
        policy = RlnavBCPolicy.from_pretrained(path, config=config)
        pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(path))
    except unreadable as exc:
        raise refused(exc, path) from None
    check_finite(path / "model.safetensors", policy.state_dict().items())
    return LeRobotPolicy(policy, pre, name or f"bc {policy.config.backbone}")


def load_bc_run(run: Path, record: dict[str, Any]) -> LeRobotPolicy:
    """A finished ``rlnav train --algo bc`` run's policy (its ``pretrained_model/``, the best
    checkpoint), checked against the run's record."""
    from rlnav.algos.bc.config import BCConfig
    from rlnav.runs.recipe import recipe_of_record
    from rlnav.runs.schema import RunError

    recipe_of_record(BCConfig, record, run / "config.json")  # types and ranges
    policy = load_lerobot_policy(run / "pretrained_model", name=f"bc {record['backbone']}")
    trained = policy.policy.config.backbone
    if trained != record["backbone"]:
        raise RunError(
            f"{run / 'config.json'}: key 'backbone' = {record['backbone']!r}, but "
            f"pretrained_model/config.json holds a {trained!r} policy"
        )
    return policy


def checkpoint_key(path: Path, policy: LeRobotPolicy) -> PolicyKey:
    """The row key of a bare LeRobot checkpoint (``lerobot-train``'s, no rlnav record): the
    backbone and mode, fusion and window its config holds, the seed and recipe hash of the
    ``train_config.json`` beside it (:func:`rlnav.eval.identity.checkpoint_identity`)."""
    from rlnav.eval.identity import checkpoint_identity

    cfg = policy.policy.config
    mode = cfg.backbone_mode
    backbone = cfg.backbone + (f"/{mode}" if mode != "scratch" else "")
    fusion = cfg.fusion + (f"/{cfg.n_obs_steps}" if cfg.n_obs_steps > 1 else "")
    seed, recipe = checkpoint_identity(Path(path))
    return PolicyKey("bc", backbone, fusion, seed, recipe)
