"""A suite's crash frames (``RESULTS/crashes/``): the frames before a collision of the best run
of each algo, in every family of the protocol.

The best run of an algo is its run (one training seed) with the highest success over all the
protocol's episodes; in each family its first collided episode is flown again
(:mod:`rlnav.eval.crashes`, one torch thread in reproducible mode, as the suite flew it) and
drawn. ``crashes.json`` lists them (the policy, the episode, what it touched, whether the flight
retraced the stored one); the report shows the figures.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from rlnav.core.files import atomic_write
from rlnav.suite.store import EpisodeStore

CRASHES_DIR = "crashes"


def write_crashes(record: dict[str, Any], store: EpisodeStore, results: Path) -> Path | None:
    """The crash figures of the plan ``record``'s runs in ``results/crashes/``; None where the
    suite has no learned run or no run collided."""
    from rlnav.agents import REFERENCE_NAMES
    from rlnav.core.torch_setup import torch_settings
    from rlnav.eval.crashes import crash_figure, fly_again
    from rlnav.eval.failures import episode_cause
    from rlnav.eval.run import resolve

    n = int(record["protocol"]["episodes"])
    best: dict[str, tuple[float, dict[str, Any], list[Any]]] = {}
    for p in record["policies"]:
        if p["target"] in REFERENCE_NAMES:
            continue
        episodes = store.records([(p["policy_id"], sid, n) for sid in record["specs"].values()])
        if not episodes:
            continue
        success = sum(e.success for e in episodes) / len(episodes)
        algo = p["key"]["algo"]
        if algo not in best or success > best[algo][0]:
            best[algo] = (success, p, episodes)
    out = Path(results) / CRASHES_DIR
    listed = []
    for _, (success, p, episodes) in sorted(best.items()):
        firsts = {}
        for e in episodes:
            if e.collided and e.family not in firsts:
                firsts[e.family] = e
        if not firsts:
            continue
        _, policy = resolve(p.get("weights", p["target"]))  # what was flown (fly: last)
        for family, e in firsts.items():
            with torch_settings(1, deterministic=True, reproducible=True):
                flight = fly_again(policy, e)
            stem = re.sub(r"[^A-Za-z0-9_-]+", "-", f"{p['label']}-seed{e.train_seed}-{family}")
            out.mkdir(parents=True, exist_ok=True)
            title = f"{p['label']} seed {e.train_seed} (success {success:.2f} over the protocol)"
            crash_figure(policy, e, flight, out / f"{stem.strip('-')}.png", title)
            listed.append({
                "policy": p["label"], "train_seed": e.train_seed, "family": family,
                "episode": e.episode, "world_seed": e.world_seed, "start_seed": e.start_seed,
                "cause": episode_cause(e), "retraced": flight.retraced,
                "figure": f"{stem.strip('-')}.png",
            })
    if not listed:
        return None
    atomic_write(out / "crashes.json", json.dumps(listed, indent=2).encode())
    return out
