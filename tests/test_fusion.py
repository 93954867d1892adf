"""Multi-frame fusion: what each fusion reads, and closed loop equal to the window offline."""

import numpy as np
import pytest
import torch

from rlnav.data.batch import scaled_goal
from rlnav.data.window import window_rows
from rlnav.perception.fusion import FUSIONS, FeatureWindow, FusedClassifier, GRUWindow
from rlnav.perception.registry import get_backbone

K, H, W = 3, 32, 40


def _model(fusion: str, goal: bool = False) -> FusedClassifier:
    torch.manual_seed(0)
    backbone = get_backbone("direct-rgb")(None, 16, H, W)
    return FusedClassifier(backbone, fusion, K, goal=goal).eval()


def _frames(n: int) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(1).random((n, H, W, 3), np.float32))


@pytest.mark.parametrize("fusion", FUSIONS)
def test_each_fusion_reads_what_it_says(fusion: str) -> None:
    model = _model(fusion, goal=True)
    x = _frames(2 * K).reshape(2, K, H, W, 3)
    goal = torch.tensor([[1.5, 0.3], [0.7, -1.0]])
    seen = []
    hook = model.backbone.register_forward_hook(lambda m, i, o: seen.append(len(o)))
    with torch.no_grad():
        logits = model({"rgb": x, "goal": goal})
    hook.remove()
    assert seen == [2 if fusion == "none" else 2 * K]  # none: the backbone on the newest only
    with torch.no_grad():
        older = x.clone()
        older[:, 0] = 1.0 - older[:, 0]
        moved = model({"rgb": older, "goal": goal})
        turned = model({"rgb": x, "goal": goal.flip(1)})
    assert logits.shape == (2, 5)
    assert not torch.allclose(logits, turned)  # the goal is read
    if fusion == "none":
        torch.testing.assert_close(moved, logits)  # only the newest frame counts
    else:
        assert not torch.allclose(moved, logits)  # history counts
    if fusion == "late":  # the head on each frame, logits averaged
        with torch.no_grad():
            f = model.features({"rgb": x})
            each = [model.head(torch.cat([f[:, i], scaled_goal(goal)], 1)) for i in range(K)]
        torch.testing.assert_close(logits, torch.stack(each, 1).mean(1))


@pytest.mark.parametrize("fusion", FUSIONS)
def test_closed_loop_runs_the_backbone_once_a_frame_and_equals_the_window(fusion: str) -> None:
    """Two episodes flown frame by frame with the feature cache give the logits of the
    padded windows computed offline, and the backbone sees each frame once."""
    model = _model(fusion)
    frames, starts = _frames(7), [0, 4]  # episodes: frames 0-3, then 4-6
    calls = []
    model.backbone.register_forward_hook(lambda m, i, o: calls.append(len(o)))
    cache, step, online, stepped = FeatureWindow(K), model.window_fusion.stepper(), [], []
    with torch.no_grad():
        for t in range(len(frames)):
            if t in starts:
                cache.reset()
                step.reset()
            features = model.backbone({"rgb": frames[t : t + 1]})
            online.append(model.fuse(cache.push(features)))
            stepped.append(step.logits(model.head, features))  # what every algo's policy steps
        assert calls == [1] * len(frames)
        start_of = np.array([max(s for s in starts if s <= t) for t in range(len(frames))])
        rows, pad = window_rows(np.arange(len(frames)), start_of, K)
        offline = model({"rgb": frames[torch.from_numpy(rows)]})
    assert pad[0].tolist() == [True, True, False] and pad[4].tolist() == [True, True, False]
    torch.testing.assert_close(torch.cat(online), offline, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(torch.cat(stepped), offline, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("frames", [1, K, 5])
def test_gru_window_steps_one_cell_a_frame_and_equals_the_gru_over_the_window(frames) -> None:
    """GRUWindow's running states give the state of the GRU over each padded window, over two
    episodes (reset between), with one backbone call a frame."""
    torch.manual_seed(0)
    backbone = get_backbone("direct-rgb")(None, 16, H, W)
    model = FusedClassifier(backbone, "gru", frames).eval()
    frames_, starts = _frames(9), [0, 6]
    recurrent, step = GRUWindow(model.gru, frames), model.window_fusion.stepper()
    online, stepped = [], []
    with torch.no_grad():
        for t in range(len(frames_)):
            if t in starts:
                recurrent.reset()
                step.reset()
            features = model.backbone({"rgb": frames_[t : t + 1]})
            online.append(model.head(recurrent.push(features)))
            stepped.append(step.logits(model.head, features))
        start_of = np.array([max(s for s in starts if s <= t) for t in range(len(frames_))])
        rows, _ = window_rows(np.arange(len(frames_)), start_of, frames)
        offline = model({"rgb": frames_[torch.from_numpy(rows)]})
    torch.testing.assert_close(torch.cat(online), offline, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(torch.cat(stepped), offline, rtol=1e-5, atol=1e-6)


def test_gru_depends_on_the_order_of_frames() -> None:
    model = _model("gru")
    x = _frames(K)[None]
    with torch.no_grad():
        assert not torch.allclose(model({"rgb": x}), model({"rgb": x.flip(1)}))


def test_unknown_fusion_and_wrong_window_length_are_clear_errors() -> None:
    backbone = get_backbone("direct-rgb")(None, 16, H, W)
    with pytest.raises(ValueError, match="fusion 'mean' not known; choose from none, stack"):
        FusedClassifier(backbone, "mean", K)
    with pytest.raises(ValueError, match="expected 3 frames, got 2"):
        _model("stack").fuse(torch.zeros(1, 2, 16))


def test_bench_fusion_times_every_fusion_against_the_single_frame() -> None:
    from rlnav.bench.stages import bench_fusion

    threads = torch.get_num_threads()  # the bench sets the process's; give them back
    try:
        names = [m.name for m in bench_fusion(repeats=1, seconds=0.01, frames=2)]
    finally:
        torch.set_num_threads(threads)
    assert names[:5] == [
        "supervised direct-rgb, none, 1 frame",
        "supervised direct-rgb, none, 2 frames",
        "supervised direct-rgb, stack, 2 frames",
        "supervised direct-rgb, late, 2 frames",
        "supervised direct-rgb, gru, 2 frames",
    ]
    assert "bc two-stage, gru, 2 frames" in names and "ppo direct-rgb, gru, 2 frames" in names
    assert "ppo direct-rgb, lstm, recurrent" in names  # PPO's recurrence has its own name
    assert len(names) == 32
