"""``rlnav bench bc``: BC training samples/s and the share of each step spent waiting for data.

On one demo dataset, for each backbone, it times ``steps`` optimiser steps (after 10 warm-up
steps) two ways, with the same policy, processors and batch size as ``rlnav train --algo bc``:

- ``rlnav``: frames decoded once into a uint8 cache (timed separately, as ``read s``) and
  batches sliced from it; a frozen backbone's features computed once per frame (timed as part of
  the one-off cost);
- ``lerobot``: LeRobot's ``LeRobotDataset`` in a torch ``DataLoader`` (shuffled, no workers: on
  2 cores they would take the learner's), decoding every frame's PNG in every step, the way
  ``lerobot-train`` reads it.

The ratio of the two rates is what decoding once buys.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from rich.console import Console

CONFIGS = (("direct-rgb", "scratch"), ("two-stage", "frozen"))
WARMUP = 10  # untimed steps first: the first few run 2x slower (allocator, kernel choice)


def _frozen_start(backbone: str, features_dim: int, size: list[int], out: Path) -> str:
    """A fake finished supervised run (random weights) for a frozen backbone to start from."""
    import json

    from safetensors.torch import save_file

    from rlnav.perception.registry import build_classifier

    model = build_classifier(backbone, features_dim, size[0], size[1])
    save_file(
        {k: v.contiguous() for k, v in model.state_dict().items()}, str(out / "model.safetensors")
    )
    record = {
        "algo": "supervised",
        "finished": True,
        "backbone": backbone,
        "seed": 0,
        "recipe": {"features_dim": features_dim},
        "image_size": list(size),
        "machine": {},
    }
    (out / "config.json").write_text(json.dumps(record))  # what start_weights reads
    return str(out)


def _step(trainer: Any, batch: dict[str, torch.Tensor]) -> None:
    loss, _ = trainer.policy.forward(batch)
    trainer.optimizer.zero_grad()
    loss.backward()
    trainer.optimizer.step()


def bench_one(
    demos: Path, backbone: str, mode: str, steps: int, batch_size: int
) -> dict[str, float]:
    """Samples/s and data-wait share of both ways for one backbone (see module doc)."""
    from rlnav.algos.bc.config import load_config
    from rlnav.algos.bc.train import BCTrainer

    with tempfile.TemporaryDirectory() as tmp:
        overrides: dict[str, Any] = {
            "dataset": str(demos),
            "batch_size": batch_size,
            "steps": steps,
            "flip": False,
            "backbone_mode": mode,
        }
        if mode != "scratch":
            from rlnav.demos.record import read_spec

            size = (read_spec(demos) or {}).get("size", [64, 80])
            overrides["init_from"] = _frozen_start(backbone, 256, size, Path(tmp))
        cfg = load_config(overrides=overrides)
        trainer = BCTrainer(backbone, 0, Path(tmp) / "run", cfg, Console(quiet=True))
        trainer.build()
        t0 = time.perf_counter()
        trainer.load_frames()
        once_s = time.perf_counter() - t0
        trainer.policy.train()
        out: dict[str, float] = {"one-off read s": once_s}
        for way in ("rlnav", "lerobot"):
            if way == "rlnav":
                batches = (trainer.pre(trainer.sample(i)) for i in range(steps + WARMUP))
            else:
                from rlnav.demos.record import open_demos

                loader = torch.utils.data.DataLoader(
                    open_demos(demos),
                    batch_size=batch_size,
                    shuffle=True,
                    num_workers=0,
                    generator=torch.Generator().manual_seed(0),
                )
                batches = (trainer.pre(b) for b in _cycle(loader))
            wait = compute = 0.0
            for i in range(steps + WARMUP):
                t0 = time.perf_counter()
                batch = next(batches)
                t1 = time.perf_counter()
                _step(trainer, batch)
                t2 = time.perf_counter()
                if i >= WARMUP:
                    wait, compute = wait + t1 - t0, compute + t2 - t1
            out[f"{way} samples/s"] = steps * batch_size / (wait + compute)
            out[f"{way} data-wait share"] = wait / (wait + compute)
        return out


def _cycle(loader: Any) -> Any:
    while True:
        yield from loader


def bench_bc(
    demos: Path, steps: int, batch_size: int, console: Console
) -> dict[str, dict[str, float]]:
    """:func:`bench_one` for every configuration, printed as it goes."""
    results = {}
    for backbone, mode in CONFIGS:
        console.print(f"  {backbone} {mode} ...")
        results[f"{backbone} {mode}"] = bench_one(demos, backbone, mode, steps, batch_size)
    return results
