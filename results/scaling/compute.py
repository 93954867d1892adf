"""Success against training wall-clock, every algo's scaling curve on one figure per family.

    python results/scaling/compute.py results/scaling results/scaling-48k results/demos \
        results/ppo-steps                      # writes results/scaling/compute.png

Reads each suite's ``leaderboard.json``, ``plan.json`` and ``units.json`` (as ``plot.py``
does): every tagged run row (``supervised direct-rgb [6000 frames]``, ``bc direct-rgb [800
episodes]``, ``ppo privileged-map/frozen [128000 steps]``) is a point at its runs' mean
training minutes on this machine, with its 95% interval; one line per algo, backbone and kind
of budget, the first suite's references as flat lines. The minutes are the wall times the
suites measured on 2 cores, beside whatever else ran (each suite's docs say what), and a run's
own minutes only (not the data, demos or supervised run it reads).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

# results/scaling/plot.py, beside this file
from plot import TAGGED, reference_line, training_minutes


def points(results: Path) -> list[tuple[str, str, float, list[float]]]:
    """(family, curve, minutes, success [mid, lo, hi]) of each tagged row with a time."""
    board = json.loads((results / "leaderboard.json").read_text())
    minutes = training_minutes(results)
    out = []
    for row in board["rows"]:
        tagged = TAGGED.match(row["policy"])
        if not tagged or row["policy"] not in minutes:
            continue
        curve = f"{tagged['policy']} ({tagged['unit']}"
        curve += f" + {tagged['extra']})" if tagged["extra"] else ")"
        curve += " last" if tagged["last"] else ""
        out.append((row["family"], curve, minutes[row["policy"]], row["success"]))
    return out


def main(folders: list[Path]) -> Path:
    first = json.loads((folders[0] / "leaderboard.json").read_text())
    rows = [p for f in folders for p in points(f)]
    families = list(dict.fromkeys(r[0] for r in rows))
    fig, axes = plt.subplots(1, len(families), figsize=(6 * len(families), 4.5), squeeze=False)
    for ax, family in zip(axes[0], families, strict=True):
        curves: dict[str, list[tuple[float, list[float]]]] = {}
        for fam, curve, minutes, success in rows:
            if fam == family:
                curves.setdefault(curve, []).append((minutes, success))
        for curve, pts in sorted(curves.items()):
            pts.sort()
            x = [p[0] for p in pts]
            mid, lo, hi = ([p[1][i] for p in pts] for i in range(3))
            err = [[m - low for m, low in zip(mid, lo, strict=True)],
                   [high - m for m, high in zip(mid, hi, strict=True)]]
            ax.errorbar(x, mid, yerr=err, marker="o", capsize=3, label=curve)
        for row in first["rows"]:
            if row["family"] == family and not row["train_seeds"]:
                reference_line(ax, row)
        ax.set_xscale("log")
        ax.set_xlabel("training wall-clock per run, minutes on 2 cores (log)")
        ax.set_ylabel("success (95% interval)")
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{family} test worlds")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    out = Path(__file__).parent / "compute.png"
    fig.savefig(out, dpi=120)
    return out


if __name__ == "__main__":
    print(main([Path(a) for a in sys.argv[1:]] or [Path("results/scaling")]))
