"""``rlnav eval-offline``: the paper's offline table for one run on labelled test frames.

Columns as the paper's: accuracy (the predicted primitive is the label), top-2 accuracy (it is
one of the two cheapest by the cost), safe (its swept disc clears the true world, or the frame's
point cloud for real frames), safe@2m (the first 2 m do); plus the 5x5 confusion matrix (rows:
label, columns: prediction), and for two-stage runs stage 1's own metrics (abs-rel, RMSE,
delta < 1.25 for depth; mean and median angular error for normals). Written as
``eval_<split>.json`` with ``confusion_<split>.png`` and ``examples_<split>.png`` beside.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from rlnav.core import libm
from rlnav.core.files import atomic_write
from rlnav.data.format import FrameDataset
from rlnav.data.labels import goal_term
from rlnav.eval.bootstrap import bootstrap_interval, ratio_of
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.viz import depth_image, finite_json, normal_image, save_figure, save_png

EXAMPLES = 6  # frames in the examples figure


def classification_metrics(
    pred: np.ndarray, ds: FrameDataset, goal_weight: float = 0.0
) -> dict[str, Any]:
    """Accuracy, top-2, safe, safe@2m (fractions) and the confusion matrix; with
    ``goal_weight`` > 0 against the route task's label (costs plus the goal term)."""
    label = ds.field("label").astype(np.int64)
    costs = ds.field("costs")
    if goal_weight > 0:
        ds.require_goal(f"a run trained with goal_weight={goal_weight}")
        costs = costs + goal_term(ds.field("goal")[:, 1], goal_weight)
        label = costs.argmin(axis=1)  # = labels.goal_labels
    top2 = np.argsort(costs, axis=1, kind="stable")[:, :2]
    rows = np.arange(len(pred))
    confusion = np.zeros((5, 5), dtype=np.int64)
    np.add.at(confusion, (label, pred), 1)
    hits = {
        "accuracy": pred == label,
        "top2_accuracy": (top2 == pred[:, None]).any(axis=1),
        "safe": ds.field("safe")[rows, pred],
        "safe2m": ds.field("safe2m")[rows, pred],
    }
    return {
        "frames": len(pred),
        **{k: float(v.mean()) for k, v in hits.items()},
        "intervals": window_intervals(hits, ds.field("window")),
        "confusion": confusion.tolist(),
        "prediction_distribution": (np.bincount(pred, minlength=5) / len(pred)).tolist(),
    }


def window_intervals(hits: dict[str, np.ndarray], window: np.ndarray) -> dict[str, list[float]]:
    """95% bootstrap intervals [low, high] of each per-frame rate in ``hits``, resampling the
    collector's windows (the frames of one window are one flight, not independent draws)."""
    _, group = np.unique(window, return_inverse=True)
    counts = np.bincount(group)[None].astype(np.float64)
    out = {}
    for name, hit in hits.items():
        sums = np.bincount(group, weights=hit.astype(np.float64))[None]
        cells = {"hits": sums, "frames": counts}
        _, low, high = bootstrap_interval(cells, ratio_of("hits", "frames"))
        out[name] = [low, high]
    return out


def geometry_metrics(
    depth_pred: np.ndarray, normal_pred: np.ndarray | None, ds: FrameDataset
) -> dict[str, float]:
    """Stage 1's metrics over valid pixels: abs-rel, RMSE (m), delta < 1.25, and with
    ``normal_pred`` the normals' mean and median angular error (deg)."""
    depth = ds.field("depth")
    valid = depth > 0
    p, t = depth_pred[valid], depth[valid]
    ratio = np.maximum(p / t, t / p)
    metrics = {
        "abs_rel": float(np.mean(np.abs(p - t) / t)),
        "rmse_m": float(np.sqrt(np.mean((p - t) ** 2))),
        "delta_1.25": float(np.mean(ratio < 1.25)),
    }
    if normal_pred is None:
        return metrics
    normal = ds.field("normal")
    nv = np.linalg.norm(normal, axis=-1) > 0.5
    cos = np.clip((normal_pred[nv] * normal[nv]).sum(-1), -1.0, 1.0)
    angle = np.degrees(libm.arccos(cos))
    return {
        **metrics,
        "normal_mean_deg": float(angle.mean()),
        "normal_median_deg": float(np.median(angle)),
    }


def _project_path(
    points: np.ndarray, k: dict[str, float], scale: int, drop: float = 0.3
) -> np.ndarray:
    """Robot-frame path points (n, 2), drawn ``drop`` m below the camera, -> pixels (m, 2)."""
    x, z = -points[:, 1], points[:, 0] + 0.1
    keep = z > 0.3
    u = (k["fx"] * x[keep] / z[keep] + k["cx"]) * scale
    v = (k["fy"] * drop / z[keep] + k["cy"]) * scale
    return np.stack([u, v], 1)


def examples_figure(
    ds: FrameDataset,
    pred: np.ndarray,
    depth_pred: np.ndarray | None,
    normal_pred: np.ndarray | None,
    path: Path,
    scale: int = 3,
) -> Path:
    """Rows of: RGB with the chosen (red) and the best (green) primitive drawn 0.3 m below the
    camera (red over green where they agree), then, where given, predicted depth beside the true
    depth and predicted normals beside the true normals (as the paper's Fig. 5)."""
    k = ds.meta["intrinsics"]
    paths = DEFAULT_PRIMITIVES.sample()
    idx = np.linspace(0, len(ds) - 1, EXAMPLES).astype(int)
    rows = []
    for i in idx:
        f = ds[int(i)]
        rgb = cv2.resize(f["rgb"], None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        rgb = np.ascontiguousarray(rgb)
        for prim, colour in ((int(f["label"]), (40, 200, 40)), (int(pred[i]), (230, 30, 30))):
            pts = _project_path(paths[prim], k, scale)
            cv2.polylines(rgb, [np.round(pts).astype(np.int32)], False, colour, 3, cv2.LINE_AA)
        panels = [rgb]
        images = [] if depth_pred is None else [depth_image(depth_pred[i]), depth_image(f["depth"])]
        if normal_pred is not None:
            images += [normal_image(normal_pred[i]), normal_image(f["normal"])]
        for img in images:
            panels.append(
                cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            )
        gap = np.full((rgb.shape[0], 6, 3), 255, np.uint8)
        rows.append(np.concatenate([x for p in panels for x in (p, gap)][:-1], 1))
        rows.append(np.full((6, rows[-1].shape[1], 3), 255, np.uint8))
    return save_png(path, np.concatenate(rows[:-1], 0))


def confusion_figure(confusion: np.ndarray, title: str, path: Path) -> Path:
    """The 5x5 confusion matrix as a heat map with counts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n.replace("_", "\n") for n in DEFAULT_PRIMITIVES.names]
    share = confusion / np.maximum(confusion.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(4.6, 4.2), dpi=120)
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for (r, c), v in np.ndenumerate(confusion):
        ax.text(
            c,
            r,
            str(v),
            ha="center",
            va="center",
            fontsize=8,
            color="white" if share[r, c] > 0.5 else "black",
        )
    ax.set_xticks(range(5), names, fontsize=7)
    ax.set_yticks(range(5), names, fontsize=7)
    ax.set_xlabel("prediction")
    ax.set_ylabel("label (cheapest by the cost)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def _fields(model: Any, ds: FrameDataset) -> tuple[str, ...]:
    from rlnav.data.batch import batch_fields

    keys = tuple(model.backbone.obs_keys)
    if "map" in keys:
        ds.require_map("a classifier that reads the privileged map")
    fields = batch_fields(keys)
    if getattr(model, "goal", False):
        ds.require_goal("a classifier that reads the goal")
        return (*fields, "goal")
    return fields


@torch.inference_mode()
def predict_logits(
    model: Any, ds: FrameDataset, batch_size: int = 256, geometry: str = "observed"
) -> np.ndarray:
    """Logits (N, P) for every frame; ``geometry="true"`` feeds stage 2 the true geometry."""
    from rlnav.data.batch import to_batch
    from rlnav.data.window import require_windows, take_windows

    model.eval()
    out = []
    fields = _fields(model, ds)
    frames = int(getattr(model, "frames", 1))  # a fused classifier reads windows
    require_windows(ds, frames, "the run's frames")
    for start in range(0, len(ds), batch_size):
        idx = np.arange(start, min(start + batch_size, len(ds)))
        obs, _ = to_batch(take_windows(ds, idx, fields, frames))
        if geometry == "true":
            out.append(model.from_geometry(obs["depth"], obs["normal"], obs.get("goal")))
        else:
            out.append(model(obs))
    return torch.cat(out).numpy()


@torch.inference_mode()
def _predict_chain(model: Any, ds: FrameDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A two-stage run in one pass: (logits (N, P), depth (N, H, W) m, normals (N, H, W, 3))."""
    from rlnav.data.batch import to_batch

    model.eval()
    logits, depths, normals = [], [], []
    fields = _fields(model, ds)
    for start in range(0, len(ds), 256):
        obs, _ = to_batch(ds.take(np.arange(start, min(start + 256, len(ds))), fields))
        d, n = model.backbone.predict_geometry(obs["rgb"])
        # = model(obs), stage 1 run once
        logits.append(model.from_geometry(d, n, obs.get("goal")).numpy())
        depths.append(d.numpy())
        normals.append(n.numpy())
    return np.concatenate(logits), np.concatenate(depths), np.concatenate(normals)


def _classifier(run: Path) -> tuple[Any, dict[str, Any]]:
    """A finished supervised run's network and record (offline metrics score a classifier's
    predictions on labelled frames; the other algos' policies are flown by ``rlnav eval``)."""
    from rlnav.runs import RunError, load_policy, read_record

    record = read_record(run)
    if record["algo"] != "supervised":
        raise RunError(f"{run}: a {record['algo']} run, not a supervised one")
    policy = load_policy(run)
    return policy.model, policy.record  # type: ignore[attr-defined]


def evaluate_run(
    run: str, data: Path, out: Path | None = None, seed: int = 0, split: str = "test"
) -> dict[str, Any]:
    """Evaluate a finished run (or ``"random"``, uniform predictions under ``seed``)."""
    from rlnav.core.torch_setup import torch_settings
    from rlnav.perception.fusion import FusedClassifier
    from rlnav.perception.registry import TwoStageBackbone

    ds = FrameDataset.open(data)
    ds.require_split(split, f"--split {split}")
    depth_pred = normal_pred = None
    if run == "random":
        pred = np.random.default_rng(seed).integers(5, size=len(ds))
        out = Path(out or f"runs/random-seed{seed}")
        info: dict[str, Any] = {"variant": "random", "seed": seed}
    else:
        model, config = _classifier(Path(run))
        out = Path(out or run)
        frames = int(config.get("frames", 1))
        variant = config["backbone"] + (f" {config['fusion']}/{frames}" if frames > 1 else "")
        info = {"variant": variant, "seed": config["seed"]}
        # one thread in reproducible mode, as rlnav eval flies: the same logits, so the same
        # argmax on a near tie, on every CPU
        with torch_settings(1, deterministic=True, reproducible=True):
            if isinstance(model.backbone, TwoStageBackbone) and not isinstance(
                model, FusedClassifier
            ):
                logits, depth_pred, normal_pred = _predict_chain(model, ds)
                if not model.backbone.uses_normals:  # depth-only: its normal head is untrained
                    normal_pred = None
            else:
                logits = predict_logits(model, ds)
        pred = logits.argmax(axis=1)
    weight = 0.0 if run == "random" else float(config["recipe"].get("goal_weight", 0.0))
    result = {
        **info,
        "data": str(data),
        "split": split,
        **classification_metrics(pred, ds, weight),
    }
    if depth_pred is not None:
        result["geometry"] = geometry_metrics(depth_pred, normal_pred, ds)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / f"eval_{split}.json", finite_json(result, indent=2))
    confusion_figure(
        np.array(result["confusion"]),
        f"{result['variant']} seed {result['seed']}: accuracy {result['accuracy']:.1%}",
        out / f"confusion_{split}.png",
    )
    examples_figure(ds, pred, depth_pred, normal_pred, out / f"examples_{split}.png")
    return result
