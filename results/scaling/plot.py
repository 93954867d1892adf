"""Success against a budget, per family, from a scaling suite's leaderboard.

    python results/scaling/plot.py results/scaling    # writes results/scaling/scaling.png
    python results/scaling/plot.py results/dagger     # writes results/dagger/dagger.png
    python results/scaling/plot.py results/scaling results/scaling-48k   # adds the 48k points

Reads the suite's ``leaderboard.json``, ``plan.json`` and ``units.json``. A run's budget is the
number and unit in its tag (``supervised direct-rgb [6000 frames]``,
``bc+dagger direct-rgb [10 rounds]``); one line per algo and backbone (``bc`` and ``bc+dagger``
are one line: DAgger with 0 rounds is plain BC; a second budget on top of a point,
``[800 episodes + 10 rounds]``, is a line of its own, and so is a tag ending in ``last``: runs
flown at their last checkpoint) with its 95% interval (over test worlds and
training seeds, as the leaderboard computes it), each point labelled with its runs' mean
training time on this machine (``units.json``), the references as flat lines. The figure is
named after the suite's folder.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

TAGGED = re.compile(
    r"^(?P<policy>.+) \[(?P<amount>\d+) (?P<unit>frames|rounds|episodes|steps)"
    r"(?: \+ (?P<extra>\d+ (?:rounds|steps)))?(?P<last> last)?\]$"
)
EXTRA_LABELS = {"rounds": "DAgger rounds", "steps": "steps"}
AXIS_LABELS = {
    "frames": "cost-labelled training frames",
    "rounds": "DAgger rounds",
    "episodes": "demonstration episodes",
    "steps": "training steps",
}


def training_minutes(results: Path) -> dict[str, float]:
    """Mean training minutes per policy label (``algo backbone [tag]``), from the plan's
    policies and the units' wall times."""
    plan = json.loads((results / "plan.json").read_text())
    units = json.loads((results / "units.json").read_text())
    times: dict[str, list[float]] = {}
    for policy in plan["policies"]:
        unit = units.get(Path(policy["target"]).name)
        key = policy["key"]
        if unit and key.get("tag"):
            label = f"{key['algo']} {key['backbone']} [{key['tag']}]"
            times.setdefault(label, []).append(unit["seconds"] / 60)
    return {label: sum(v) / len(v) for label, v in times.items()}


def reference_line(ax: plt.Axes, row: dict) -> None:
    """A leaderboard row (a reference policy's) as a flat grey line labelled at the right."""
    ax.axhline(row["success"][0], ls=":", lw=1, color="grey")
    ax.annotate(
        row["policy"],
        (1.0, row["success"][0]),
        xycoords=("axes fraction", "data"),
        ha="right",
        va="bottom",
        fontsize=7,
        color="grey",
    )


def main(results: Path, *more: Path) -> Path:
    """The figure of ``results`` (written there), with the tagged runs of the suites ``more``
    (flown on the same protocol) added to its curves."""
    board = json.loads((results / "leaderboard.json").read_text())
    minutes = training_minutes(results)
    for other in more:
        extra = json.loads((other / "leaderboard.json").read_text())
        if extra["protocol"] != board["protocol"]:
            raise SystemExit(f"{other}: flown on another protocol than {results}")
        board["rows"] += [r for r in extra["rows"] if TAGGED.match(r["policy"])]
        minutes |= training_minutes(other)
    families = list(dict.fromkeys(row["family"] for row in board["rows"]))
    fig, axes = plt.subplots(1, len(families), figsize=(5.5 * len(families), 4), squeeze=False)
    for ax, family in zip(axes[0], families, strict=True):
        curves: dict[str, list[tuple[int, list[float], str]]] = {}
        unit = "frames"
        for row in board["rows"]:
            if row["family"] != family:
                continue
            tagged = TAGGED.match(row["policy"])
            if tagged:
                unit = tagged["unit"]
                curve = tagged["policy"].replace("bc+dagger ", "bc ")
                if tagged["extra"]:  # a budget on top of a point: its own curve (a marker)
                    amount, what = tagged["extra"].split()
                    curve += f" + {amount} {EXTRA_LABELS[what]}"
                if tagged["last"]:  # flown at its last checkpoint (a suite's ``fly: last``)
                    curve += " (last checkpoint)"
                curves.setdefault(curve, []).append(
                    (int(tagged["amount"]), row["success"], row["policy"])
                )
            else:
                reference_line(ax, row)
        times: dict[int, dict[str, float]] = {}  # per budget: each distinct time, its point
        for policy, points in sorted(curves.items()):
            points.sort()
            x = [p[0] for p in points]
            mid, lo, hi = ([p[1][i] for p in points] for i in range(3))
            if len(points) == 1:  # a lone point: its interval as an error bar
                err = [[mid[0] - lo[0]], [hi[0] - mid[0]]]
                ax.errorbar(x, mid, yerr=err, marker="s", capsize=4, ls="none", label=policy)
            else:
                ax.plot(x, mid, marker="o", label=policy)
                ax.fill_between(x, lo, hi, alpha=0.2)
            for amount, success, label in points:
                if label in minutes:
                    text = f"{minutes[label]:.1f} min"
                    at = times.setdefault(amount, {})
                    at[text] = min(at.get(text, success[0]), success[0])
        for amount, at in times.items():
            # each time beside its point; times whose points lie close (within 0.06) stacked
            # below the lowest of them, so that none is drawn over another
            order = sorted(at.items(), key=lambda item: -item[1])
            groups: list[list[tuple[str, float]]] = []
            for text, y in order:
                if groups and groups[-1][0][1] - y < 0.06:
                    groups[-1].append((text, y))
                else:
                    groups.append([(text, y)])
            for group in groups:
                low = min(y for _, y in group)
                for k, (text, _) in enumerate(group):
                    ax.annotate(
                        text,
                        (amount, low),
                        textcoords="offset points",
                        xytext=(4, -10 - 9 * k),
                        fontsize=7,
                    )
        ticks = sorted({p[0] for points in curves.values() for p in points})
        # a log axis for budgets that grow by factors; symlog keeps a budget of 0 on it
        ax.set_xscale("log" if ticks and ticks[0] > 0 else "symlog")
        ax.set_xticks(ticks, [f"{t:,}" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel(AXIS_LABELS[unit])
        ax.set_ylabel("success (95% interval)")
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{family} test worlds ({board['protocol']['episodes']} episodes)")
        ax.legend(fontsize=8, loc="lower right", bbox_to_anchor=(1.0, 0.22))
    fig.tight_layout()
    out = results / f"{results.resolve().name}.png"
    fig.savefig(out, dpi=120)
    return out


if __name__ == "__main__":
    folders = [Path(a) for a in sys.argv[1:]] or [Path("results/scaling")]
    print(main(*folders))
