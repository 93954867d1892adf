"""``rlnav bench soak``: vector envs stepped for a long time, memory sampled as they go.

A leak shows as memory that keeps growing after the warm-up (caches filled, the first worlds
made). The soak steps ``envs`` subprocess envs with random actions (fresh worlds at every
reset, as training sees them) and samples the resident memory of this process and its workers
every ``every`` steps; growth is the last samples' level over the level at the end of the
warm-up.
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

from rlnav.sim.env import NavEnv, in_one_thread

WARMUP_SHARE = 0.1  # the first 10% of the steps fill caches and are not counted as growth


@dataclass
class SoakResult:
    """Memory samples of a soak: ``steps`` (env steps, all envs), ``rss_mib`` (this process
    and its workers), and the rate."""

    envs: int
    steps: list[int] = field(default_factory=list)
    rss_mib: list[float] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def growth(self) -> float:
        """Memory at the end over memory at the end of the warm-up, minus 1 (the median of
        the last three samples, so that one sample's noise is no trend)."""
        warm = next((i for i, s in enumerate(self.steps) if s >= WARMUP_SHARE * self.steps[-1]), 0)
        end = float(np.median(self.rss_mib[-3:]))
        return end / self.rss_mib[warm] - 1.0

    @property
    def steps_per_s(self) -> float:
        return self.steps[-1] / self.seconds if self.seconds else 0.0


def resident_mib(process: psutil.Process) -> float:
    """Resident memory (MiB) of ``process`` and its children."""
    total = 0
    for p in [process, *process.children(recursive=True)]:
        with contextlib.suppress(psutil.NoSuchProcess):  # a worker that just exited
            total += p.memory_info().rss
    return total / 2**20


def soak(
    envs: int = 8,
    steps: int = 1_000_000,
    every: int = 10_000,
    family: str = "mixed",
    seed: int = 0,
    on_sample: Callable[[int, float], None] | None = None,
) -> SoakResult:
    """Step ``envs`` subprocess NavEnvs (64x80 rgb + goal, route task) with random actions for
    ``steps`` env steps in all, sampling memory every ``every`` steps."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(
        functools.partial(in_one_thread, NavEnv),
        n_envs=envs,
        seed=seed,
        env_kwargs={"family": family, "obs_keys": ["rgb"], "goal": True},
        vec_env_cls=SubprocVecEnv,
    )
    me = psutil.Process()
    rng = np.random.default_rng(seed)
    result = SoakResult(envs)
    try:
        venv.reset()
        done, next_sample = 0, 0
        t0 = time.perf_counter()
        while done < steps:
            venv.step(rng.integers(0, 5, envs))
            done += envs
            if done >= next_sample:
                result.steps.append(done)
                result.rss_mib.append(resident_mib(me))
                if on_sample is not None:
                    on_sample(done, result.rss_mib[-1])
                next_sample += every
        result.seconds = time.perf_counter() - t0
    finally:
        venv.close()
    return result


def plot_soak(result: SoakResult, path: Path) -> None:
    """Memory over env steps, the warm-up shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rlnav.sim.viz import save_figure

    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(result.steps, result.rss_mib, marker=".", lw=1)
    ax.axvspan(0, WARMUP_SHARE * result.steps[-1], color="0.9", label="warm-up")
    ax.set_xlabel("env steps (all envs)")
    ax.set_ylabel("resident memory, MiB")
    ax.set_title(f"{result.envs} subprocess envs: {result.growth:+.1%} after the warm-up")
    ax.legend(loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)
