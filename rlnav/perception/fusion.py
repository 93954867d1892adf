"""Multi-frame fusion over any backbone: a window of K frames -> five logits.

The backbone turns each frame of a window (see ``rlnav.data.window``) into features; a fusion
turns the K feature vectors (oldest first) into logits:

- ``none``: the newest frame's features alone (the backbone runs on the newest frame only);
- ``stack``: the K feature vectors concatenated, one linear head;
- ``late``: the linear head on each frame's features, the K logits averaged (the paper's
  suggestion of integrating several frames' predictions);
- ``gru``: a GRU cell run over the K feature vectors, the head on its last state.

The ``goal`` observation, when read, is the newest frame's and joins the head's input. In closed
loop, :class:`FeatureWindow` keeps the features of the last K frames, so that the backbone runs
once per new frame (the window is padded at an episode's start with the first frame's features,
as the window itself is with the first frame). :class:`GRUWindow` does the same for ``gru``
with one GRU cell step per frame instead of a pass over the whole window.
"""

from __future__ import annotations

from collections import deque

import torch
from torch import Tensor, nn

from rlnav.data.batch import scaled_goal
from rlnav.perception.registry import Backbone

FUSIONS = ("none", "stack", "late", "gru")


def head_inputs(fusion: str, frames: int, features_dim: int, extra: int, gru_hidden: int) -> int:
    """The input size of the head after ``fusion`` of ``frames`` feature vectors of
    ``features_dim`` with ``extra`` more inputs (the scaled goal); per frame for ``late``."""
    if fusion not in FUSIONS:
        raise ValueError(f"fusion {fusion!r} not known; choose from {', '.join(FUSIONS)}")
    if fusion == "stack":
        return frames * features_dim + extra
    return (gru_hidden if fusion == "gru" else features_dim) + extra


def fuse(
    fusion: str, head: nn.Module, gru: nn.GRU | None, features: Tensor, extra: list[Tensor]
) -> Tensor:
    """Logits (B, P) of ``head`` after ``fusion`` of per-frame features (B, K, F), oldest
    first, with ``extra`` tensors (B, E) (the newest goal) joining the head's input."""
    if fusion == "none":
        return head(torch.cat([features[:, -1], *extra], dim=1))
    if fusion == "stack":
        return head(torch.cat([features.flatten(1), *extra], dim=1))
    if fusion == "gru":
        assert gru is not None
        _, last = gru(features)
        return head(torch.cat([last[-1], *extra], dim=1))
    # late: the head on every frame at once (B, K, P), the logits averaged
    k = features.shape[1]
    each = [e[:, None].expand(-1, k, -1) for e in extra]
    return head(torch.cat([features, *each], dim=2)).mean(dim=1)


class FusedClassifier(nn.Module):
    """A backbone, a fusion of ``frames`` frames and a linear head over the primitives.

    ``forward`` takes a window: each image key (B, K, ...) (channels last or first per frame, as
    the backbone takes single frames) and ``goal`` (B, 2) or (B, K, 2) (the newest is used);
    it returns logits (B, n_primitives). ``fuse`` does the same from per-frame features
    (B, K, features_dim), which is what closed loop calls with :class:`FeatureWindow`.
    """

    def __init__(
        self,
        backbone: Backbone,
        fusion: str = "none",
        frames: int = 1,
        n_primitives: int = 5,
        goal: bool = False,
        hidden: int = 128,
    ) -> None:
        super().__init__()
        if fusion not in FUSIONS:
            raise ValueError(f"fusion {fusion!r} not known; choose from {', '.join(FUSIONS)}")
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        self.backbone, self.fusion, self.goal = backbone, fusion, goal
        self.frames: int = frames
        f = backbone.features_dim
        self.gru = nn.GRU(f, hidden, batch_first=True) if fusion == "gru" else None
        self.head = nn.Linear(
            head_inputs(fusion, frames, f, 2 if goal else 0, hidden), n_primitives
        )
        # NHWC activations, as PrimitiveClassifier: faster for these small convolutions.
        self.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys read: the backbone's, then ``goal`` if used."""
        return tuple(self.backbone.obs_keys) + (("goal",) if self.goal else ())

    def features(self, window: dict[str, Tensor]) -> Tensor:
        """Per-frame features (B, K, features_dim) of a window (the backbone on B x K frames)."""
        keys = [k for k in self.backbone.obs_keys if k in window]
        b, k = window[keys[0]].shape[:2]
        flat = {key: window[key].reshape(b * k, *window[key].shape[2:]) for key in keys}
        return self.backbone(flat).reshape(b, k, -1)

    def fuse(self, features: Tensor, goal: Tensor | None = None) -> Tensor:
        """Logits (B, P) from per-frame features (B, K, F), oldest first (``none``: or the
        newest alone, (B, 1, F)), and the newest goal."""
        newest_only = self.fusion == "none" and features.shape[1] == 1  # all ``none`` reads
        if features.shape[1] != self.frames and not newest_only:
            raise ValueError(f"expected {self.frames} frames, got {features.shape[1]}")
        return fuse(self.fusion, self.head, self.gru, features, self._extra(goal))

    def forward(self, window: dict[str, Tensor]) -> Tensor:
        if self.fusion == "none":  # only the newest frame is read: the backbone sees it alone
            window = {k: v[:, -1:] if k in self.backbone.obs_keys else v for k, v in window.items()}
        return self.fuse(self.features(window), window.get("goal"))

    def head_on_state(self, state: Tensor, goal: Tensor | None = None) -> Tensor:
        """Logits (B, P) from the GRU's last state (B, hidden) (``gru`` only; what closed
        loop calls with :class:`GRUWindow`) and the newest goal."""
        return self.head(torch.cat([state, *self._extra(goal)], dim=1))

    def _extra(self, goal: Tensor | None) -> list[Tensor]:
        """The head's inputs beside the features: the newest goal, scaled, when read."""
        if not self.goal:
            return []
        if goal is None:
            raise KeyError("this classifier reads the 'goal' observation; none was given")
        return [scaled_goal(goal[:, -1] if goal.dim() == 3 else goal)]

    def from_geometry(self, depth: Tensor, normal: Tensor, goal: Tensor | None = None) -> Tensor:
        """Logits from given windows of depth (B, K, H, W) and normals (B, K, H, W, 3)
        (stage 2 alone; two-stage backbones only), and the goal when read."""
        if self.fusion == "none":
            depth, normal = depth[:, -1:], normal[:, -1:]
        b, k = depth.shape[:2]
        flat = self.backbone.from_geometry(  # type: ignore[operator]
            depth.reshape(b * k, *depth.shape[2:]), normal.reshape(b * k, *normal.shape[2:])
        )
        return self.fuse(flat.reshape(b, k, -1), goal)

    def fusion_parameters(self) -> list[nn.Parameter]:
        """The parameters after the backbone: the fusion's and the head's."""
        return [p for n, p in self.named_parameters() if not n.startswith("backbone.")]


class FeatureWindow:
    """The features of an episode's last K frames, for closed loop: :meth:`push` the newest
    frame's features (1, F) and get the window (1, K, F), padded at the episode's start with
    the first frame's features; :meth:`reset` at every episode start."""

    def __init__(self, frames: int) -> None:
        self.frames = frames
        self._features: deque[Tensor] = deque(maxlen=frames)

    def reset(self) -> None:
        """Forget the last episode's frames."""
        self._features.clear()

    def push(self, features: Tensor) -> Tensor:
        """Add the newest frame's features (1, F); the window (1, K, F), oldest first."""
        if not self._features:
            self._features.extend([features] * self.frames)
        else:
            self._features.append(features)
        return torch.stack(list(self._features), dim=1)


class GRUWindow:
    """Closed loop for ``gru``: the GRU's last state over the episode's last K frames, in one
    cell step per new frame.

    It keeps K-1 running states, those of the windows starting at each of the last K-1 frames;
    a new frame steps them and a fresh zero state at once (a batch of K), the oldest is the
    window's state and the other K-1 are kept. At an episode's start the first frame's K-1
    copies (the padding) are stepped through first. The result equals the GRU over the padded
    window up to float rounding. :meth:`push` takes the newest features (1, F) and returns the
    state (1, hidden); :meth:`reset` at every episode start.
    """

    def __init__(self, gru: nn.GRU, frames: int) -> None:
        if gru.num_layers != 1 or gru.bidirectional or not gru.batch_first:
            raise ValueError("GRUWindow steps a one-layer, one-way, batch-first GRU")
        self.gru, self.frames = gru, frames
        self._states: Tensor | None = None  # (K-1, hidden)

    def reset(self) -> None:
        """Forget the last episode's frames."""
        self._states = None

    def _step(self, states: Tensor, features: Tensor) -> Tensor:
        w: list[Tensor] = [
            getattr(self.gru, f"{n}_l0") for n in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")
        ]
        return torch.gru_cell(features.expand(states.shape[0], -1), states, *w)

    def push(self, features: Tensor) -> Tensor:
        """The newest frame's features (1, F) -> the GRU state over the window (1, hidden)."""
        zero = features.new_zeros(1, self.gru.hidden_size)
        if self._states is None:  # the padding: K-1 copies of the first frame
            states = zero[:0]
            for _ in range(self.frames - 1):
                states = self._step(torch.cat([states, zero]), features)
            self._states = states
        out = self._step(torch.cat([self._states, zero]), features)
        self._states = out[1:]
        return out[:1]
