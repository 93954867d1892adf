"""The LeRobot config of rlnav's five-primitive classifier policy (type ``rlnav_bc``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode
from lerobot.optim.optimizers import AdamWConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from rlnav.data.window import MAX_FRAMES, delta_indices
from rlnav.perception.fusion import FUSIONS
from rlnav.perception.registry import MODES

IMAGE_KEY = "observation.images.rgb"
GOAL_KEY = "observation.goal"
#: LeRobot feature name of each rlnav observation key.
FEATURE_OF = {
    "rgb": IMAGE_KEY,
    "depth": "observation.depth",
    "normal": "observation.normal",
    "map": "observation.map",
    "goal": GOAL_KEY,
}


@PreTrainedConfig.register_subclass("rlnav_bc")
@dataclass
class RlnavBCConfig(PreTrainedConfig):
    """A registered rlnav backbone on the camera, the scaled ``goal`` beside its features, and an
    MLP head classifying the five primitives (cross-entropy on the action index).

    Attributes:
        backbone: an rlnav backbone name (``two-stage``, ``direct-rgb``, ...). features_dim: its
        feature size. backbone_mode: ``scratch``, ``finetune`` or ``frozen`` (the last two start
        from ``init_from``, a finished rlnav supervised run folder). head_hidden: hidden units of
        the head (0: linear). n_obs_steps: frames per decision K (a window read through
        LeRobot's ``observation_delta_indices``, one decision apart, oldest first; padded at
        an episode's start with its first frame). fusion: how the K frames' backbone features
        are joined (``none``, ``stack``, ``late``, ``gru``; rlnav.perception.fusion).
        gru_hidden: the GRU's state size. n_primitives: number of actions. use_goal: read
        ``observation.goal`` when the dataset has it. label_smoothing: cross-entropy's.
        flip_augmentation: mirror each training sample left to right with probability 1/2
        (images, normals' x, goal bearing, primitive k -> 4 - k), as ``rlnav train --algo bc``
        does with ``flip: true``, so that ``lerobot-train`` trains the same recipe.
        optimizer_*: the AdamW preset; scheduler_*: the cosine schedule (warm-up, decay steps and
        final rate).

    A discrete action must not be normalised: LeRobot's normaliser casts its statistics to the
    tensor's dtype, so every mode but IDENTITY returns wrong int64 actions.
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )
    fusion: str = "none"
    gru_hidden: int = 128
    backbone: str = "two-stage"
    features_dim: int = 256
    backbone_mode: str = "scratch"
    init_from: str = ""
    head_hidden: int = 64
    n_primitives: int = 5
    use_goal: bool = True
    label_smoothing: float = 0.0
    flip_augmentation: bool = True
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 50
    scheduler_decay_steps: int = 3000
    scheduler_decay_lr: float = 1e-5

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backbone_mode not in MODES:
            raise ValueError(
                f"backbone_mode={self.backbone_mode!r}; expected one of {', '.join(MODES)}"
            )
        if self.backbone_mode != "scratch" and not self.init_from:
            raise ValueError(f"backbone_mode={self.backbone_mode} needs init_from=RUN")
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion={self.fusion!r}; expected one of {', '.join(FUSIONS)}")
        if not 1 <= self.n_obs_steps <= MAX_FRAMES:
            raise ValueError(f"n_obs_steps={self.n_obs_steps}; expected 1..{MAX_FRAMES}")
        for name, low, high in (
            ("features_dim", 4, 65536),
            ("head_hidden", 0, 65536),
            ("gru_hidden", 1, 65536),
            ("n_primitives", 5, 5),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name}={value!r}; expected a whole number in [{low}, {high}]")

    @property
    def observation_delta_indices(self) -> list[int] | None:
        return delta_indices(self.n_obs_steps) if self.n_obs_steps > 1 else None

    @property
    def action_delta_indices(self) -> list[int] | None:
        return None

    @property
    def reward_delta_indices(self) -> list[int] | None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,  # shrunk to a shorter run's steps
        )

    def validate_features(self) -> None:
        from rlnav.perception.registry import get_backbone

        needed = [FEATURE_OF[k] for k in get_backbone(self.backbone).obs_keys]
        have = dict(self.input_features or {})
        missing = [k for k in needed if k not in have]
        if missing:
            raise ValueError(
                f"rlnav_bc with backbone {self.backbone!r} needs the feature(s) "
                f"{', '.join(missing)}; the dataset has {', '.join(have) or 'none'}"
            )
        action = (self.output_features or {}).get("action")
        if action is None or action.type is not FeatureType.ACTION or tuple(action.shape) != (1,):
            raise ValueError(f"rlnav_bc needs an 'action' feature of shape (1,), got {action}")
