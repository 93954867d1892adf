"""``rlnav train --algo supervised``: the paper's recipe on cost-labelled frames.

Two-stage backbones train in two phases, as the paper did: stage 1 (RGB -> depth and normals)
with its own losses, then stage 2 and the head on the *true* depth and normals with
cross-entropy; the chain is what is evaluated. Every other backbone trains end to end on its
observation keys with cross-entropy, plus its auxiliary losses where it declares them
(``direct-rgb-aux``: depth and normals against the true ones). Horizontal-flip augmentation
mirrors images, negates the normals' x and maps label k to 4 - k. Model selection keeps the
epoch with the best validation score (stage 1: lowest validation loss; otherwise highest
validation accuracy of the whole chain). A run directory holds::

    config.json        recipe, backbone, seed, datasets (meta hashes), versions, command, best
    model.safetensors  the selected weights (loaded without pickles)
    metrics.csv        one row per epoch; tb/ the same for TensorBoard
    checkpoint.pt      while running: state after the last finished epoch (for --resume)
"""

from __future__ import annotations

import copy
import csv
import json
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from safetensors.torch import save as save_tensors
from torch import Tensor, nn

from rlnav.algos.supervised.config import SupervisedConfig, load_config
from rlnav.algos.supervised.model import Classifier, build_model
from rlnav.algos.supervised.resume import read_checkpoint
from rlnav.core.files import atomic_write, replacing, sweep_temporaries
from rlnav.core.torch_setup import REPRODUCIBLE_ENV, torch_settings
from rlnav.data.batch import IMAGE_FIELDS, batch_fields, to_batch
from rlnav.data.format import FrameDataset
from rlnav.data.labels import goal_labels
from rlnav.data.window import require_windows, take_windows
from rlnav.perception.fusion import FusedClassifier
from rlnav.perception.registry import TwoStageBackbone, get_backbone
from rlnav.runs.load import start_weights
from rlnav.runs.recipe import train_command
from rlnav.runs.schema import RunError, base_record, finished_before
from rlnav.world.config import ConfigError


def ensure_dataset(
    path: str,
    family: str,
    split: str,
    frames: int,
    seed: int,
    console: Console,
    window: int = 1,
    map: bool = False,
) -> FrameDataset:
    """Open a dataset, collecting it first (``rlnav data collect``, windows of ``window``
    frames) if the folder is absent, or finishing that collection if it was interrupted (a
    dataset the run collected itself, with these settings; any other incomplete dataset is a
    DatasetError). ``map``: collect the privileged map too."""
    from rlnav.data.collect import CollectConfig, collect
    from rlnav.data.format import complete_shards, read_meta

    root = Path(path)
    config = CollectConfig(family, split, frames, seed, window=window, map=map)
    if not root.exists():
        console.print(f"{root}: not there yet; collecting {frames} {family} {split} frames")
        collect(config, root, console=console)
    elif (root / "meta.json").is_file():
        meta = read_meta(root)
        own = meta.get("collect") == config.recorded()
        if own and complete_shards(root) != list(range(int(meta.get("shards", 0)))):
            console.print(f"{root}: an interrupted collection; finishing it")
            collect(config, root, resume=True, console=console)
    return FrameDataset.open(root)


def _fields(cfg: SupervisedConfig, obs_keys: tuple[str, ...]) -> tuple[str, ...]:
    """The dataset fields a batch needs: images and label, the map when the backbone reads it,
    the goal, the costs to relabel."""
    return (
        batch_fields(obs_keys)
        + (("goal",) if cfg.goal else ())
        + (("costs",) if cfg.goal_weight else ())
    )


def _take(
    ds: FrameDataset, idx: np.ndarray, cfg: SupervisedConfig, obs_keys: tuple[str, ...]
) -> dict[str, np.ndarray]:
    """The batch's fields for frames ``idx``, images as windows when ``frames`` > 1."""
    return take_windows(ds, idx, _fields(cfg, obs_keys), cfg.frames)


def _batch(
    arrays: dict[str, np.ndarray], cfg: SupervisedConfig, flip: np.ndarray | None = None
) -> tuple[dict[str, Tensor], Tensor]:
    """Dataset arrays -> (observations, labels); with ``goal_weight`` the label is the route
    task's (stored costs + goal term), before any flip mirrors it with the image and goal."""
    if cfg.goal_weight > 0:
        label = goal_labels(arrays["costs"], arrays["goal"][:, 1], cfg.goal_weight)
        arrays = {**arrays, "label": label}
    return to_batch(arrays, flip)


@dataclass
class _Phase:
    name: str
    epochs: int
    params: list[nn.Parameter]


def _phases(model: Classifier, cfg: SupervisedConfig) -> list[_Phase]:
    b = model.backbone
    if isinstance(b, TwoStageBackbone) and cfg.backbone_mode == "scratch":
        after = (
            model.fusion_parameters()
            if isinstance(model, FusedClassifier)
            else list(model.head.parameters())
        )
        stage2 = list(b.stage2.parameters()) + after
        phases = [_Phase("stage2", cfg.epochs, stage2)]
        if cfg.stage1_epochs > 0:
            phases.insert(0, _Phase("stage1", cfg.stage1_epochs, list(b.stage1.parameters())))
        return phases
    return [_Phase("classifier", cfg.epochs, [p for p in model.parameters() if p.requires_grad])]


def _frames(obs: dict[str, Tensor]) -> dict[str, Tensor]:
    """A batch of windows (B, K, ...) as a batch of their B * K frames (images only)."""
    return {k: v.flatten(0, 1) if k in IMAGE_FIELDS else v for k, v in obs.items()}


def _loss(model: Classifier, phase: str, obs: dict[str, Tensor], label: Tensor) -> Tensor:
    if phase == "stage1":
        if isinstance(model, FusedClassifier):  # stage 1 learns from every frame of a window
            obs = _frames(obs)
        return sum(model.backbone.aux_losses(obs, obs).values(), torch.zeros(()))
    stage2 = phase == "stage2"
    b = model.backbone
    if not stage2 and b.joint_aux and b.mode != "frozen":  # the auxiliary targets join in
        if isinstance(model, FusedClassifier):  # every frame of a window is a target
            logits, frames = model(obs), _frames(obs)
            aux = b.aux_losses(frames, frames)
        else:
            logits, aux = model.logits_and_aux(obs)
        return nn.functional.cross_entropy(logits, label) + sum(aux.values(), torch.zeros(()))
    logits = (
        model.from_geometry(obs["depth"], obs["normal"], obs.get("goal")) if stage2 else model(obs)
    )
    return nn.functional.cross_entropy(logits, label)


@torch.inference_mode()
def _validate(
    model: Classifier, phase: str, ds: FrameDataset, batch: int, cfg: SupervisedConfig
) -> tuple[float, float]:
    """(validation loss, validation score: higher is better)."""
    model.eval()
    losses, correct = [], 0
    for start in range(0, len(ds), batch):
        idx = np.arange(start, min(start + batch, len(ds)))
        obs, label = _batch(_take(ds, idx, cfg, model.backbone.obs_keys), cfg)
        if phase == "stage1":
            losses.append(float(_loss(model, phase, obs, label)) * len(idx))
            continue
        chain = model(obs)  # the score is the whole chain's accuracy
        logits = (
            model.from_geometry(obs["depth"], obs["normal"], obs.get("goal"))
            if phase == "stage2"
            else chain
        )
        losses.append(float(nn.functional.cross_entropy(logits, label)) * len(idx))
        correct += int((chain.argmax(1) == label).sum())
    loss = sum(losses) / len(ds)
    return loss, (-loss if phase == "stage1" else correct / len(ds))


def train_supervised(
    backbone: str,
    seed: int,
    out: Path,
    cfg: SupervisedConfig,
    resume: bool = False,
    console: Console | None = None,
) -> Path:
    """Train, select on validation, and write the run directory ``out``; returns it.

    Torch's settings (threads, deterministic algorithms, oneDNN) hold for the call only.
    """
    console = console or Console()
    out = Path(out)
    reads_map = "map" in get_backbone(backbone).obs_keys  # an unknown name fails here
    # --resume continues only the same algo, backbone, seed and settings (issue 11: another
    # seed, rate or batch size was mixed in silently, another backbone was a traceback)
    if finished_before(out, "supervised", backbone, seed, asdict(cfg), resume):
        console.print(f"{out}: already finished")
        return out
    train = ensure_dataset(
        cfg.train_data, cfg.family, "train", cfg.train_frames, cfg.data_seed, console, cfg.frames,
        reads_map,
    )
    val = ensure_dataset(
        cfg.val_data, cfg.family, "val", cfg.val_frames, cfg.data_seed + 1, console, cfg.frames,
        reads_map,
    )
    for ds in (train, val):  # the shards are what was collected, before they are recorded
        ds.verify()
    train.require_split("train", "train_data")
    val.require_split("val", "val_data")
    require_windows(train, cfg.frames, "train_data")
    require_windows(val, cfg.frames, "val_data")
    if cfg.goal_weight > 0 and not cfg.goal:
        raise ConfigError(
            f"goal_weight={cfg.goal_weight} labels with the goal term, which a classifier "
            "cannot follow without reading the goal: set goal=true as well"
        )
    if reads_map:
        train.require_map(f"the {backbone} backbone (train_data)")
        val.require_map(f"the {backbone} backbone (val_data)")
    if cfg.goal:
        train.require_goal("goal=true (train_data)")
        val.require_goal("goal=true (val_data)")
    with torch_settings(cfg.threads, deterministic=True, reproducible=cfg.reproducible) as machine:
        if cfg.reproducible and not machine["reproducible_mode"]:
            wanted = " ".join(f"{k}={v}" for k, v in REPRODUCIBLE_ENV.items())
            console.print(
                f"[yellow]warning: reproducible=true, but this process did not start with "
                f"{wanted} (rlnav's command sets them): the weights may differ on another CPU"
            )
        return _train(backbone, seed, out, cfg, train, val, machine, resume, console)


def _train(
    backbone: str,
    seed: int,
    out: Path,
    cfg: SupervisedConfig,
    train: FrameDataset,
    val: FrameDataset,
    machine: dict[str, Any],
    resume: bool,
    console: Console,
) -> Path:
    from torch.utils.tensorboard import SummaryWriter

    h, w = train.shards[0]["depth"].shape[1:]
    torch.manual_seed(seed)
    model = build_model(backbone, cfg.features_dim, h, w, cfg.goal, cfg.fusion, cfg.frames)
    if cfg.backbone_mode != "scratch":
        _init_backbone(model, backbone, cfg, (int(h), int(w)))
    phases = _phases(model, cfg)
    out.mkdir(parents=True, exist_ok=True)
    sweep_temporaries(out)  # what a killed earlier run left
    record = base_record(
        "supervised",
        backbone,
        seed,
        asdict(cfg),
        machine,
        train_command("supervised", backbone, seed, out, cfg, load_config()),
        env={
            "size": [int(h), int(w)],
            "obs_keys": list(model.backbone.obs_keys),
            "goal": cfg.goal,
        },
        datasets={
            "train": {
                "path": str(cfg.train_data),
                "hash": train.digest(),
                "content_sha256": train.content_hash(),
                "frames": len(train),
            },
            "val": {
                "path": str(cfg.val_data),
                "hash": val.digest(),
                "content_sha256": val.content_hash(),
                "frames": len(val),
            },
        },
        fusion=cfg.fusion,
        frames=cfg.frames,
    )
    record["image_size"] = [int(h), int(w)]
    start_phase, start_epoch, history = 0, 0, []
    best: dict[str, Any] = {}
    ckpt_path = out / "checkpoint.pt"
    if resume and ckpt_path.exists():
        resumed = read_checkpoint(ckpt_path, model, phases, lambda phase: _adam(phase, cfg))
        model.load_state_dict(resumed.model)
        start_phase, start_epoch = resumed.phase, resumed.next_epoch
        best, history = resumed.best, resumed.history
        console.print(f"resuming {out} at phase {phases[start_phase].name}, epoch {start_epoch}")
    elif resume and (out / "model.safetensors").exists():
        console.print(f"{out}: already finished")
        return out
    atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
    writer = SummaryWriter(str(out / "tb"))
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console) as progress:
        for p_index in range(start_phase, len(phases)):
            phase = phases[p_index]
            optim = _adam(phase, cfg)
            if p_index == start_phase and start_epoch > 0:
                optim.load_state_dict(resumed.optim)
            else:
                best = {}
            first = start_epoch if p_index == start_phase else 0
            task = progress.add_task(phase.name, total=phase.epochs, completed=first, info="")
            for epoch in range(first, phase.epochs):
                row = _epoch(model, phase, optim, train, val, cfg, seed, p_index, epoch)
                history.append(row)
                info = (
                    f"loss {row['train_loss']:.3f} val {row['val_loss']:.3f}"
                    + (f" acc {row['val_score']:.3f}" if phase.name != "stage1" else "")
                    + f" {row['samples_per_s']:,.0f} samples/s"
                )
                progress.update(task, advance=1, info=info)
                for k in ("train_loss", "val_loss", "val_score", "samples_per_s"):
                    writer.add_scalar(f"{phase.name}/{k}", row[k], epoch)
                if not best or row["val_score"] > best["score"]:
                    best = {"state": copy.deepcopy(model.state_dict()), "score": row["val_score"]}
                _write_csv(out / "metrics.csv", history)
                _checkpoint(ckpt_path, model, optim, p_index, epoch, best, history)
            model.load_state_dict(best["state"])  # model selection on validation
    writer.close()
    record["best"] = _best_epochs(history)
    # whole or not at all: a kill mid-write left a truncated file under its final name
    atomic_write(
        out / "model.safetensors",
        save_tensors({k: v.contiguous() for k, v in model.state_dict().items()}),
    )
    record["finished"] = True
    record["data_wait_share"] = float(np.mean([r["data_wait_share"] for r in history]))
    atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
    ckpt_path.unlink(missing_ok=True)
    console.print(
        f"wrote {out} (best: "
        + ", ".join(f"{k} {v['val_score']:.3f}" for k, v in record["best"].items())
        + ")"
    )
    return out


def _init_backbone(
    model: Classifier, backbone: str, cfg: SupervisedConfig, size: tuple[int, int]
) -> None:
    """Load ``cfg.init_from``'s backbone weights in ``cfg.backbone_mode``."""
    if not cfg.init_from:
        raise RunError(
            f"backbone_mode={cfg.backbone_mode} needs init_from=RUN (a finished run to start from)"
        )
    state = start_weights(cfg.init_from, backbone, model.backbone.features_dim, size)
    model.backbone.set_mode(cfg.backbone_mode, state)


def _best_epochs(history: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per phase, the selected epoch (best validation score, first on ties) and its score."""
    best: dict[str, dict[str, Any]] = {}
    for row in history:
        kept = best.get(row["phase"])
        if kept is None or row["val_score"] > kept["val_score"]:
            best[row["phase"]] = {"val_score": row["val_score"], "epoch": row["epoch"]}
    return best


def _epoch(
    model: Classifier,
    phase: _Phase,
    optim: torch.optim.Optimizer,
    train: FrameDataset,
    val: FrameDataset,
    cfg: SupervisedConfig,
    seed: int,
    p_index: int,
    epoch: int,
) -> dict[str, Any]:
    # Every epoch draws from its own stream (seed, phase, epoch): a resumed run is identical.
    rng = np.random.default_rng([seed, p_index, epoch])
    torch.manual_seed(int(rng.integers(2**31)))
    order = rng.permutation(len(train))
    flips = rng.random(len(train)) < 0.5 if cfg.flip else np.zeros(len(train), bool)
    model.train()
    t0 = time.perf_counter()
    wait, total_loss = 0.0, 0.0
    batches = [order[i : i + cfg.batch_size] for i in range(0, len(order), cfg.batch_size)]
    for obs, label, waited in _prefetched(train, batches, flips, cfg, model.backbone.obs_keys):
        wait += waited
        loss = _loss(model, phase.name, obs, label)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        total_loss += float(loss.detach()) * len(label)
    elapsed = time.perf_counter() - t0
    val_loss, val_score = _validate(model, phase.name, val, 256, cfg)
    return {
        "phase": phase.name,
        "epoch": epoch,
        "train_loss": total_loss / len(order),
        "val_loss": val_loss,
        "val_score": val_score,
        "samples_per_s": len(order) / elapsed,
        "data_wait_share": wait / elapsed,
    }


def _prefetched(
    ds: FrameDataset,
    batches: list[np.ndarray],
    flips: np.ndarray,
    cfg: SupervisedConfig,
    obs_keys: tuple[str, ...],
) -> Iterator[tuple[dict[str, Tensor], Tensor, float]]:
    """(observations, labels, seconds waited) per batch; the next batch is read and converted in
    a background thread while the model trains on this one (torch and numpy's copies release
    the GIL), so the trainer waits only when reading is slower than a step."""
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="rlnav-data") as pool:

        def load(idx: np.ndarray) -> tuple[dict[str, Tensor], Tensor]:
            return _batch(_take(ds, idx, cfg, obs_keys), cfg, flips[idx])

        pending = pool.submit(load, batches[0]) if batches else None
        for i in range(len(batches)):
            assert pending is not None
            t_wait = time.perf_counter()
            obs, label = pending.result()
            waited = time.perf_counter() - t_wait
            pending = pool.submit(load, batches[i + 1]) if i + 1 < len(batches) else None
            yield obs, label, waited


def _write_csv(path: Path, history: list[dict[str, Any]]) -> None:
    with replacing(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)


def _adam(phase: _Phase, cfg: SupervisedConfig) -> torch.optim.Optimizer:
    """The optimizer a phase trains with."""
    return torch.optim.Adam(phase.params, lr=cfg.lr, weight_decay=cfg.weight_decay)


def _checkpoint(
    path: Path,
    model: nn.Module,
    optim: torch.optim.Optimizer,
    phase: int,
    epoch: int,
    best: dict[str, Any],
    history: list[dict[str, Any]],
) -> None:
    state = {
        "model": model.state_dict(),
        "optim": optim.state_dict(),
        "phase": phase,
        "epoch": epoch,
        "best_state": best["state"],
        "best_score": best["score"],
        "history": json.dumps(history),
    }
    with replacing(path) as tmp:
        torch.save(state, tmp)
