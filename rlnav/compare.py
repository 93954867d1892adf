"""The main job: a small end-to-end comparison on the built-in worlds.

A composition, with no loops of its own: it renders a gallery of every family, trains the
supervised two-stage and direct-RGB policies on a small cost-labelled dataset with several seeds
(``rlnav.algos``), loads every run through ``rlnav.runs.load_policy`` and flies them with the
reference policies (random, straight, the privileged route follower and the privileged expert)
through ``rlnav eval``'s code (``rlnav.eval``) on the same test episodes, writing
``gallery.png``, ``episodes.jsonl``, ``summary.json``, ``summary.md`` (each number with a 95%
bootstrap interval over test worlds and training seeds), ``trajectories.png`` and
``closed_loop.png``.
"""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from rlnav.eval.closed_loop import EvalSpec
from rlnav.eval.figures import metric_bars
from rlnav.eval.run import evaluate_targets, print_summary, resolve_all, write_results
from rlnav.sim.viz import family_gallery, save_png
from rlnav.world.config import known_families

REFERENCES = ("random", "straight", "route-follower", "expert")
SUPERVISED_BACKBONES = ("two-stage", "direct-rgb")


def gallery(out: Path, families: list[str]) -> Path:
    """One sheet per family (its first test world): top-down view, RGB, depth, normals."""
    return save_png(out / "gallery.png", family_gallery(families, "test"))


def train_supervised_runs(
    seeds: range, frames: int, epochs: int, console: Console, reproducible: bool = True
) -> list[Path]:
    """Train (or reuse) the small supervised runs of the main job; their run folders."""
    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised

    cfg = load_config(
        overrides={
            "epochs": epochs,
            "stage1_epochs": epochs,
            "train_frames": frames,
            "val_frames": max(frames // 5, 32),
            "train_data": f"data/quickstart-{frames}/train",
            "val_data": f"data/quickstart-{frames}/val",
            "reproducible": reproducible,
        }
    )
    mode = "" if reproducible else "-fast"
    runs = []
    for backbone in SUPERVISED_BACKBONES:
        for seed in seeds:
            run = Path(f"runs/quickstart/{backbone}-seed{seed}-{frames}x{epochs}{mode}")
            runs.append(train_supervised(backbone, seed, run, cfg, resume=True, console=console))
    return runs


def run_compare(
    out: Path,
    episodes: int = 10,
    seed: int = 0,
    families: list[str] | None = None,
    console: Console | None = None,
    supervised_frames: int = 1500,
    supervised_epochs: int = 6,
    supervised_seeds: int = 3,
    reproducible: bool = True,
) -> list[dict]:
    """The whole main job; returns the summary rows (``supervised_frames=0``: no training).

    The supervised policies train with seeds ``seed .. seed + supervised_seeds - 1``.
    """
    console = console or Console()
    # the route families (building is the roam test's: its route is a 600 m tour)
    families = families or [f for f in known_families() if f not in ("mixed", "building")] + [
        "mixed"
    ]
    out.mkdir(parents=True, exist_ok=True)
    console.print(f"gallery -> {gallery(out, families)}")
    targets = list(REFERENCES)
    if supervised_frames > 0:
        runs = train_supervised_runs(
            range(seed, seed + supervised_seeds),
            supervised_frames,
            supervised_epochs,
            console,
            reproducible,
        )
        targets += [str(r) for r in runs]
    policies = resolve_all(targets)
    specs = [EvalSpec(f, "route", "test", episodes, seed) for f in families]
    episodes_done = evaluate_targets(policies, specs, console, reproducible=reproducible)
    command = (
        f"rlnav compare --out {out} --episodes {episodes} --seed {seed} "
        f"--supervised-frames {supervised_frames} --supervised-epochs {supervised_epochs} "
        f"--seeds {supervised_seeds}" + ("" if reproducible else " --fast")
    )
    rows = write_results(episodes_done, out, command)
    metric_bars(rows, out / "closed_loop.png", "route_progress", "mean route progress")
    print_summary(rows, console)
    console.print(
        f"results in {out}/ (gallery.png, episodes.jsonl, summary.json, summary.md, "
        "trajectories.png, closed_loop.png)"
    )
    return rows
