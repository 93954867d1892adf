"""Multi-frame fusion over any backbone: a window of K frames -> one head input, for every algo.

The backbone turns each frame of a window (see ``rlnav.data.window``) into features; a fusion
turns the K feature vectors (oldest first) and the newest goal into what the head reads:

- ``none``: the newest frame's features alone (the backbone runs on the newest frame only);
- ``stack``: the K feature vectors concatenated, one head;
- ``late``: the head on each frame's features, its K outputs averaged (the paper's suggestion
  of integrating several frames' predictions);
- ``gru``: a GRU (:data:`GRU_HIDDEN` units) run over the K feature vectors, the head on its
  last state.

:class:`WindowFusion` is the one implementation: its training forward over a window
(:meth:`WindowFusion.join`, :meth:`WindowFusion.pool`) and its closed-loop step
(:meth:`WindowFusion.stepper`, one backbone call per new frame, the same numbers as the window)
are what the supervised classifier (:class:`FusedClassifier`), the ``rlnav_bc`` LeRobot policy
and PPO's features extractor (``rlnav.algos.ppo.model.NavExtractor``) all call, so a fusion's
name is one model in every algo. The head is each algo's own: a linear layer (supervised), the
config's MLP (BC), SB3's actor-critic networks (PPO, which runs them per frame for ``late``).
In closed loop the window is padded at an episode's start with the first frame's features, as
the window itself is with the first frame.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from rlnav.data.batch import scaled_goal
from rlnav.perception.registry import Backbone

FUSIONS = ("none", "stack", "late", "gru")
GRU_HIDDEN = 128  # the ``gru`` fusion's state size in every algo


def head_inputs(
    fusion: str, frames: int, features_dim: int, extra: int, gru_hidden: int = GRU_HIDDEN
) -> int:
    """The input size of the head after ``fusion`` of ``frames`` feature vectors of
    ``features_dim`` with ``extra`` more inputs (the scaled goal); per frame for ``late``."""
    if fusion not in FUSIONS:
        raise ValueError(f"fusion {fusion!r} not known; choose from {', '.join(FUSIONS)}")
    if fusion == "stack":
        return frames * features_dim + extra
    return (gru_hidden if fusion == "gru" else features_dim) + extra


def make_gru(fusion: str, features_dim: int, hidden: int = GRU_HIDDEN) -> nn.GRU | None:
    """The GRU a ``gru`` fusion runs over the window (None for the other fusions). The network
    that fuses owns it as its ``gru`` attribute, so its weights are ``gru.*`` in a checkpoint."""
    return nn.GRU(features_dim, hidden, batch_first=True) if fusion == "gru" else None


class WindowFusion:
    """One fusion of ``frames`` frames: how per-frame features (B, K, F), oldest first, and the
    head's extra inputs (the scaled newest goal) become the head's input, over a window in
    training and one frame a step in closed loop.

    It holds no parameters of its own: ``gru`` (from :func:`make_gru`) belongs to the network
    using the fusion, which keeps checkpoints' tensor names as they were.
    """

    def __init__(self, name: str, frames: int, gru: nn.GRU | None = None) -> None:
        if name not in FUSIONS:
            raise ValueError(f"fusion {name!r} not known; choose from {', '.join(FUSIONS)}")
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        if (name == "gru") != (gru is not None):
            raise ValueError("a gru fusion needs its GRU, and only a gru fusion has one")
        self.name, self.frames, self.gru = name, frames, gru

    def frame_features(
        self,
        encode: Callable[[dict[str, Tensor]], Tensor],
        window: dict[str, Tensor],
        keys: Sequence[str],
    ) -> Tensor:
        """Per-frame features (B, K, F) of the windows (B, K, ...) under ``keys``: ``encode``
        (a backbone) on all B x K frames at once; ``none`` reads the newest frame only, so
        the backbone sees it alone and the result is (B, 1, F)."""
        if self.name == "none":
            window = {key: window[key][:, -1:] for key in keys}
        b, k = window[keys[0]].shape[:2]
        flat = {key: window[key].reshape(b * k, *window[key].shape[2:]) for key in keys}
        return encode(flat).reshape(b, k, -1)

    def join(self, features: Tensor, extra: Sequence[Tensor] = ()) -> Tensor:
        """The head's input from per-frame features (B, K, F) (``none``: or the newest alone,
        (B, 1, F)) and ``extra`` tensors (B, E): (B, D), or (B, K, D) for ``late``, whose
        head runs on each frame (then :meth:`pool`)."""
        k = features.shape[1]
        if k != self.frames and not (self.name == "none" and k == 1):
            raise ValueError(f"expected {self.frames} frames, got {k}")
        if self.name == "none":
            return torch.cat([features[:, -1], *extra], dim=1)
        if self.name == "stack":
            return torch.cat([features.flatten(1), *extra], dim=1)
        if self.name == "gru":
            assert self.gru is not None
            _, last = self.gru(features)
            return torch.cat([last[-1], *extra], dim=1)
        each = [e[:, None].expand(-1, k, -1) for e in extra]
        return torch.cat([features, *each], dim=2)

    def pool(self, outputs: Tensor) -> Tensor:
        """The head's outputs on :meth:`join`'s input -> one per sample: ``late``'s (B, K, P)
        averaged over the frames, the others' (B, P) as they are."""
        return outputs.mean(dim=1) if self.name == "late" else outputs

    def logits(
        self, head: Callable[[Tensor], Tensor], features: Tensor, extra: Sequence[Tensor] = ()
    ) -> Tensor:
        """``head``'s outputs (B, P) after this fusion of per-frame features (B, K, F)."""
        return self.pool(head(self.join(features, extra)))

    def stepper(self) -> FusionStep:
        """A closed-loop step of this fusion for one episode at a time (:class:`FusionStep`)."""
        return FusionStep(self)


class FusionStep:
    """Closed loop of a :class:`WindowFusion`: :meth:`push` the newest frame's features (1, F)
    and get what :meth:`WindowFusion.join` gives on the episode's padded window, while the
    backbone runs once per frame (the features of the last K frames are kept,
    :class:`FeatureWindow`; ``gru`` keeps running states instead, :class:`GRUWindow`; ``none``
    the newest alone). :meth:`reset` at every episode start."""

    def __init__(self, fusion: WindowFusion) -> None:
        self.fusion = fusion
        self._window: FeatureWindow | GRUWindow
        if fusion.gru is not None:
            self._window = GRUWindow(fusion.gru, fusion.frames)
        else:
            self._window = FeatureWindow(1 if fusion.name == "none" else fusion.frames)

    def reset(self) -> None:
        """Forget the last episode's frames."""
        self._window.reset()

    def push(self, features: Tensor, extra: Sequence[Tensor] = ()) -> Tensor:
        """The newest frame's features (1, F) and extra inputs (1, E) -> the head's input."""
        kept = self._window.push(features)
        if isinstance(self._window, GRUWindow):  # the GRU's state over the window
            return torch.cat([kept, *extra], dim=1)
        return self.fusion.join(kept, extra)

    def logits(
        self, head: Callable[[Tensor], Tensor], features: Tensor, extra: Sequence[Tensor] = ()
    ) -> Tensor:
        """``head``'s outputs (1, P) for the newest frame's features (1, F)."""
        return self.fusion.pool(head(self.push(features, extra)))


class FusedClassifier(nn.Module):
    """A backbone, a :class:`WindowFusion` of ``frames`` frames and a linear head over the
    primitives.

    ``forward`` takes a window: each image key (B, K, ...) (channels last or first per frame, as
    the backbone takes single frames) and ``goal`` (B, 2) or (B, K, 2) (the newest is used);
    it returns logits (B, n_primitives). ``fuse`` does the same from per-frame features
    (B, K, features_dim); closed loop steps ``window_fusion.stepper()`` with ``head`` and
    :meth:`extra`.
    """

    def __init__(
        self,
        backbone: Backbone,
        fusion: str = "none",
        frames: int = 1,
        n_primitives: int = 5,
        goal: bool = False,
        hidden: int = GRU_HIDDEN,
    ) -> None:
        super().__init__()
        self.backbone, self.fusion, self.goal = backbone, fusion, goal
        self.frames: int = frames
        f = backbone.features_dim
        self.gru = make_gru(fusion, f, hidden)
        self.window_fusion = WindowFusion(fusion, frames, self.gru)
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
        """Per-frame features (B, K, features_dim) of a window (the backbone on B x K frames;
        ``none``: the newest frame's alone, (B, 1, features_dim))."""
        keys = [k for k in self.backbone.obs_keys if k in window]
        return self.window_fusion.frame_features(self.backbone, window, keys)

    def fuse(self, features: Tensor, goal: Tensor | None = None) -> Tensor:
        """Logits (B, P) from per-frame features (B, K, F), oldest first (``none``: or the
        newest alone, (B, 1, F)), and the newest goal."""
        return self.window_fusion.logits(self.head, features, self.extra(goal))

    def forward(self, window: dict[str, Tensor]) -> Tensor:
        return self.fuse(self.features(window), window.get("goal"))

    def extra(self, goal: Tensor | None) -> list[Tensor]:
        """The head's inputs beside the features: the newest goal (B, 2) or window of goals
        (B, K, 2), scaled, when read."""
        if not self.goal:
            return []
        if goal is None:
            raise KeyError("this classifier reads the 'goal' observation; none was given")
        return [scaled_goal(goal[:, -1] if goal.dim() == 3 else goal)]

    def from_geometry(self, depth: Tensor, normal: Tensor, goal: Tensor | None = None) -> Tensor:
        """Logits from given windows of depth (B, K, H, W) and normals (B, K, H, W, 3)
        (stage 2 alone; two-stage backbones only), and the goal when read."""
        geometry = self.window_fusion.frame_features(
            lambda f: self.backbone.from_geometry(f["depth"], f["normal"]),  # type: ignore[operator]
            {"depth": depth, "normal": normal},
            ("depth", "normal"),
        )
        return self.fuse(geometry, goal)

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
