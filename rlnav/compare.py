"""The main job: a small end-to-end comparison on the built-in worlds.

It renders a gallery of every family, trains the supervised two-stage and direct-RGB policies
on a small cost-labelled dataset (the algos that have landed), and evaluates them with the
reference policies (uniform random, always straight, and the privileged route follower that
reads the map) in closed loop on fixed test worlds, writing ``gallery.png``,
``closed_loop.json``, ``closed_loop.md`` and ``closed_loop.png``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from rlnav.env import NavEnv
from rlnav.reference_policies import REFERENCE_POLICIES, ReferencePolicy
from rlnav.viz import atomic_write, save_png, stack_rows, world_sheet
from rlnav.world.config import known_families, load_family
from rlnav.world.families import generate_world

POLICIES = REFERENCE_POLICIES
SUPERVISED_BACKBONES = ("two-stage", "direct-rgb")


@dataclass
class EpisodeResult:
    """One closed-loop episode."""

    family: str
    policy: str
    world_seed: int
    success: bool
    collided: bool
    route_progress: float
    distance_m: float
    steps: int


def gallery(out: Path, families: list[str]) -> Path:
    """One sheet per family (its first test world): top-down view, RGB, depth, normals."""
    sheets = []
    for family in families:
        config = load_family(family)
        world = generate_world(config, config.splits["test"].start)
        sheets.append(world_sheet(world, title=f"{family}: test world {world.seed}"))
    return save_png(out / "gallery.png", stack_rows(sheets))


def run_episode(env: NavEnv, policy: ReferencePolicy, world_seed: int, seed: int) -> EpisodeResult:
    """Closed-loop episode on one world with a seeded policy."""
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed, options={"world_seed": world_seed})
    distance, steps, done = 0.0, 0, False
    while not done:
        _, _, term, trunc, info = env.step(policy(env, rng))
        distance += info["distance"]
        steps += 1
        done = term or trunc
    return EpisodeResult(
        env.config.name,
        "",
        world_seed,
        bool(info["success"]),
        bool(info["collided"]),
        float(info["route_progress"]),
        distance,
        steps,
    )


def network_policy(model: torch.nn.Module) -> ReferencePolicy:
    """A trained classifier as a policy: the env's current frame -> its argmax primitive."""

    from rlnav.algos.supervised import to_batch

    def act(env: NavEnv, rng: np.random.Generator) -> int:
        f = env.frame  # converted exactly as the training batches are
        arrays = {"rgb": f.rgb[None], "depth": f.depth[None], "normal": f.normal[None]}
        obs, _ = to_batch({**arrays, "label": np.zeros(1, np.int64)})
        with torch.inference_mode():
            return int(model(obs).argmax(1)[0])

    return act


def train_supervised_policies(
    seed: int, frames: int, epochs: int, console: Console
) -> dict[str, ReferencePolicy]:
    """Train (or reuse) the small supervised runs of the main job; their policies by name."""
    from rlnav.algos.supervised import load_config, load_run, train_supervised

    cfg = load_config(
        overrides={
            "epochs": epochs,
            "stage1_epochs": epochs,
            "train_frames": frames,
            "val_frames": max(frames // 5, 32),
            "train_data": f"data/quickstart-{frames}/train",
            "val_data": f"data/quickstart-{frames}/val",
        }
    )
    policies = {}
    for backbone in SUPERVISED_BACKBONES:
        run = Path(f"runs/quickstart/{backbone}-seed{seed}-{frames}x{epochs}")
        train_supervised(backbone, seed, run, cfg, resume=True, console=console)
        model, _ = load_run(run)
        policies[f"supervised {backbone}"] = network_policy(model)
    return policies


def evaluate(
    families: list[str],
    episodes: int,
    seed: int,
    console: Console,
    policies: dict[str, ReferencePolicy] | None = None,
) -> list[EpisodeResult]:
    """Every policy on the first ``episodes`` test worlds of every family."""
    policies = policies or POLICIES
    results = []
    total = len(families) * len(policies) * episodes
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("closed-loop evaluation", total=total, rate="")
        for family in families:
            env = NavEnv(family, split="test")
            first = env.seeds.start
            for name, policy in policies.items():
                for i in range(episodes):
                    r = run_episode(env, policy, first + i, seed + i)
                    r.policy = name
                    results.append(r)
                    progress.advance(task)
                    speed = progress.tasks[0].speed
                    progress.update(task, rate=f"{speed:.1f} episodes/s" if speed else "")
    return results


def summarise(results: list[EpisodeResult]) -> list[dict]:
    """Mean success, progress and collisions per (family, policy)."""
    rows = []
    keys = sorted({(r.family, r.policy) for r in results})
    for family, policy in keys:
        sel = [r for r in results if r.family == family and r.policy == policy]
        km = sum(r.distance_m for r in sel) / 100.0
        rows.append(
            {
                "family": family,
                "policy": policy,
                "episodes": len(sel),
                "success": float(np.mean([r.success for r in sel])),
                "route_progress": float(np.mean([r.route_progress for r in sel])),
                "collisions_per_100m": float(sum(r.collided for r in sel) / km) if km else 0.0,
                "mean_steps": float(np.mean([r.steps for r in sel])),
            }
        )
    return rows


def plot(rows: list[dict], path: Path) -> None:
    """Bar chart of route progress per family and policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = sorted({r["family"] for r in rows})
    policies = sorted({r["policy"] for r in rows})
    fig, ax = plt.subplots(figsize=(9, 3.4), dpi=120)
    width = 0.8 / len(policies)
    for k, policy in enumerate(policies):
        vals = [
            next(r["route_progress"] for r in rows if r["family"] == f and r["policy"] == policy)
            for f in families
        ]
        ax.bar(np.arange(len(families)) + k * width, vals, width, label=policy)
    ax.set_xticks(np.arange(len(families)) + width * (len(policies) - 1) / 2, families)
    ax.set_ylabel("mean route progress")
    ax.set_ylim(0, 1)
    ax.set_title("Closed loop on test worlds")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def run_compare(
    out: Path,
    episodes: int = 10,
    seed: int = 0,
    families: list[str] | None = None,
    console: Console | None = None,
    supervised_frames: int = 1500,
    supervised_epochs: int = 6,
) -> list[dict]:
    """The whole main job; returns the summary rows (``supervised_frames=0``: no training)."""
    console = console or Console()
    families = families or [f for f in known_families() if f != "mixed"] + ["mixed"]
    out.mkdir(parents=True, exist_ok=True)
    console.print(f"gallery -> {gallery(out, families)}")
    policies = dict(POLICIES)
    if supervised_frames > 0:
        policies |= train_supervised_policies(seed, supervised_frames, supervised_epochs, console)
    results = evaluate(families, episodes, seed, console, policies)
    rows = summarise(results)
    atomic_write(
        out / "closed_loop.json",
        json.dumps(
            {
                "episodes": [asdict(r) for r in results],
                "summary": rows,
                "command": f"rlnav compare --out {out} --episodes {episodes} --seed {seed} "
                f"--supervised-frames {supervised_frames} --supervised-epochs "
                f"{supervised_epochs}",
            },
            indent=2,
        ).encode(),
    )
    header = "| family | policy | episodes | success | route progress | collisions / 100 m |\n"
    header += "|---|---|---|---|---|---|\n"
    lines = [
        f"| {r['family']} | {r['policy']} | {r['episodes']} | {r['success']:.2f} | "
        f"{r['route_progress']:.2f} | {r['collisions_per_100m']:.1f} |"
        for r in rows
    ]
    atomic_write(out / "closed_loop.md", (header + "\n".join(lines) + "\n").encode())
    plot(rows, out / "closed_loop.png")
    table = Table(title="closed loop, test worlds")
    for col in ("family", "policy", "episodes", "success", "progress", "coll/100m"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["family"],
            r["policy"],
            str(r["episodes"]),
            f"{r['success']:.2f}",
            f"{r['route_progress']:.2f}",
            f"{r['collisions_per_100m']:.1f}",
        )
    console.print(table)
    console.print(f"results in {out}/ (gallery.png, closed_loop.json, .md, .png)")
    return rows
