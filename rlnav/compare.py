"""The main job: a small end-to-end comparison on the built-in worlds.

It renders a gallery of every family, trains the supervised two-stage and direct-RGB policies
on a small cost-labelled dataset (the algos that have landed), and evaluates them with the
reference policies (uniform random, always straight, and the privileged route follower that
reads the map) in closed loop on fixed test worlds, writing ``gallery.png``,
``closed_loop.json``, ``closed_loop.md`` and ``closed_loop.png``. Each supervised policy is
trained with several seeds; every policy flies the same worlds, and each number comes with a 95%
bootstrap interval over the test worlds and the training seeds (``rlnav.bootstrap``).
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

from rlnav.bootstrap import bootstrap_interval, intervals_overlap, mean_of, ratio_of
from rlnav.env import NavEnv
from rlnav.reference_policies import REFERENCE_POLICIES, ReferencePolicy
from rlnav.torch_setup import torch_settings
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
    train_seed: int  # the training seed of a learned policy; -1 for a reference policy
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
        -1,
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
    seeds: range, frames: int, epochs: int, console: Console, reproducible: bool = True
) -> dict[str, dict[int, ReferencePolicy]]:
    """Train (or reuse) the small supervised runs of the main job: policy name -> {seed: policy}."""
    from rlnav.algos.supervised import load_config, load_run, train_supervised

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
    policies: dict[str, dict[int, ReferencePolicy]] = {}
    for backbone in SUPERVISED_BACKBONES:
        for seed in seeds:
            run = Path(f"runs/quickstart/{backbone}-seed{seed}-{frames}x{epochs}{mode}")
            train_supervised(backbone, seed, run, cfg, resume=True, console=console)
            model, _ = load_run(run)
            policies.setdefault(f"supervised {backbone}", {})[seed] = network_policy(model)
    return policies


def evaluate(
    families: list[str],
    episodes: int,
    seed: int,
    console: Console,
    policies: dict[str, dict[int, ReferencePolicy]] | None = None,
) -> list[EpisodeResult]:
    """Every policy (every training seed of it) on the first ``episodes`` test worlds of every
    family; episode ``i`` of every policy flies world ``i`` with start seed ``seed + i``."""
    policies = policies or {name: {-1: p} for name, p in POLICIES.items()}
    results = []
    total = len(families) * sum(len(v) for v in policies.values()) * episodes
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
            for name, by_seed in policies.items():
                for train_seed, policy in by_seed.items():
                    for i in range(episodes):
                        r = run_episode(env, policy, first + i, seed + i)
                        r.policy, r.train_seed = name, train_seed
                        results.append(r)
                        progress.advance(task)
                        speed = progress.tasks[0].speed
                        progress.update(task, rate=f"{speed:.1f} episodes/s" if speed else "")
    return results


METRICS = {
    "success": mean_of("success"),
    "route_progress": mean_of("route_progress"),
    "collisions_per_100m": ratio_of("collided", "distance_m", 100.0),
}


def summarise(results: list[EpisodeResult]) -> list[dict]:
    """Per (family, policy): each metric as [estimate, low, high], the 95% bootstrap interval
    over test worlds and training seeds (a grid of seeds x worlds)."""
    rows = []
    keys = sorted({(r.family, r.policy) for r in results})
    for family, policy in keys:
        sel = [r for r in results if r.family == family and r.policy == policy]
        seeds = sorted({r.train_seed for r in sel})
        worlds = sorted({r.world_seed for r in sel})
        cells = {
            k: np.zeros((len(seeds), len(worlds)))
            for k in ("success", "route_progress", "collided", "distance_m")
        }
        for r in sel:
            i, j = seeds.index(r.train_seed), worlds.index(r.world_seed)
            for k in cells:
                cells[k][i, j] = float(getattr(r, k))
        row: dict = {
            "family": family,
            "policy": policy,
            "episodes": len(sel),
            "train_seeds": len(seeds),
        }
        for name, stat in METRICS.items():
            row[name] = list(bootstrap_interval(cells, stat))
        row["mean_steps"] = float(np.mean([r.steps for r in sel]))
        rows.append(row)
    return rows


def _cell(value: list[float], digits: int) -> str:
    est, lo, hi = value
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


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
        vals = np.array(
            [
                next(
                    r["route_progress"]
                    for r in rows
                    if r["family"] == f and r["policy"] == policy
                )
                for f in families
            ]
        )
        err = np.abs(vals[:, 1:] - vals[:, :1]).T
        ax.bar(
            np.arange(len(families)) + k * width, vals[:, 0], width, yerr=err, capsize=2,
            label=policy,
        )
    ax.set_xticks(np.arange(len(families)) + width * (len(policies) - 1) / 2, families)
    ax.set_ylabel("mean route progress (95% interval)")
    ax.set_ylim(0, 1)
    ax.set_title("Closed loop on test worlds")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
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
    supervised_seeds: int = 3,
    reproducible: bool = True,
) -> list[dict]:
    """The whole main job; returns the summary rows (``supervised_frames=0``: no training).

    The supervised policies train with seeds ``seed .. seed + supervised_seeds - 1``.
    """
    console = console or Console()
    families = families or [f for f in known_families() if f != "mixed"] + ["mixed"]
    out.mkdir(parents=True, exist_ok=True)
    console.print(f"gallery -> {gallery(out, families)}")
    policies = {name: {-1: p} for name, p in POLICIES.items()}
    if supervised_frames > 0:
        policies |= train_supervised_policies(
            range(seed, seed + supervised_seeds),
            supervised_frames,
            supervised_epochs,
            console,
            reproducible,
        )
    # One thread for batch-1 decisions; the same kernels as training, so that another CPU makes
    # the same decisions (a single flipped argmax changes a whole trajectory).
    with torch_settings(1, deterministic=True, reproducible=reproducible):
        results = evaluate(families, episodes, seed, console, policies)
    rows = summarise(results)
    command = (
        f"rlnav compare --out {out} --episodes {episodes} --seed {seed} "
        f"--supervised-frames {supervised_frames} --supervised-epochs {supervised_epochs} "
        f"--seeds {supervised_seeds}" + ("" if reproducible else " --fast")
    )
    atomic_write(
        out / "closed_loop.json",
        json.dumps(
            {"episodes": [asdict(r) for r in results], "summary": rows, "command": command},
            indent=2,
        ).encode(),
    )
    atomic_write(out / "closed_loop.md", markdown_table(rows, command).encode())
    plot(rows, out / "closed_loop.png")
    table = Table(title="closed loop, test worlds (95% intervals over worlds and seeds)")
    for col in ("family", "policy", "seeds", "episodes", "success", "progress", "coll/100m"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["family"],
            r["policy"],
            str(r["train_seeds"]),
            str(r["episodes"]),
            _cell(r["success"], 2),
            _cell(r["route_progress"], 2),
            _cell(r["collisions_per_100m"], 1),
        )
    console.print(table)
    console.print(f"results in {out}/ (gallery.png, closed_loop.json, .md, .png)")
    return rows


def markdown_table(rows: list[dict], command: str) -> str:
    """The summary as Markdown: estimate [95% interval] per metric."""
    lines = [
        f"`{command}`; each cell: estimate [95% bootstrap interval over test worlds and training"
        " seeds]",
        "",
        "| family | policy | seeds | episodes | success | route progress | collisions / 100 m |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['family']} | {r['policy']} | {r['train_seeds']} | {r['episodes']} | "
            f"{_cell(r['success'], 2)} | {_cell(r['route_progress'], 2)} | "
            f"{_cell(r['collisions_per_100m'], 1)} |"
        )
    lines += ["", "Differences outside the intervals (the two 95% intervals do not overlap):", ""]
    lines += [f"- {text}" for text in separated_pairs(rows)] or ["- none"]
    lines += [
        "",
        "Every other difference in the table lies inside the intervals and is not a finding.",
    ]
    return "\n".join(lines) + "\n"


def separated_pairs(rows: list[dict]) -> list[str]:
    """Per family and metric, the pairs of policies whose 95% intervals do not overlap."""
    names = {
        "success": "success",
        "route_progress": "route progress",
        "collisions_per_100m": "collisions / 100 m",
    }
    out = []
    for family in sorted({r["family"] for r in rows}):
        sel = [r for r in rows if r["family"] == family]
        for key, label in names.items():
            for i, a in enumerate(sel):
                for b in sel[i + 1 :]:
                    if not intervals_overlap(tuple(a[key]), tuple(b[key])):
                        hi, lo = (a, b) if a[key][0] > b[key][0] else (b, a)
                        out.append(
                            f"{family}, {label}: {hi['policy']} {hi[key][0]:.2f} > "
                            f"{lo['policy']} {lo[key][0]:.2f}"
                        )
    return out
