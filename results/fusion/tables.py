"""Write docs/fusion-results.md's tables from the committed results (run from the repository
root), one Markdown file each under ``results/fusion/tables/``, and print them:

    python results/fusion/tables.py

Closed loop: success and route progress [95% interval] per algo and fusion, one table per
backbone and task (``results/fusion/{route,roam}/BACKBONE/summary.json``); every algo's row
reads the frozen perception, whose own closed loop (the supervised run from scratch) is the
row ``perception``. Offline: the
supervised runs' accuracy, top-2, safe and safe@2m on the test windows
(``results/fusion/offline/*/eval_test.json``).
"""

import json
from pathlib import Path

ROOT = Path("results/fusion")
FUSIONS = ("none", "stack", "late", "gru")
ALGOS = ("supervised", "bc", "ppo")


def _cell(metric: list[float], interval: bool = True) -> str:
    estimate, low, high = metric
    return f"{estimate:.2f} [{low:.2f}, {high:.2f}]" if interval else f"{estimate:.2f}"


def closed_loop(task: str, backbone: str) -> list[str]:
    """The closed-loop table of one task and backbone, or nothing when it was not run."""
    path = ROOT / task / backbone / "summary.json"
    if not path.is_file():
        return []
    rows = json.loads(path.read_text())["summary"]
    head = f"| {task}, {backbone} | " + " | ".join(FUSIONS) + " |"
    lines = [head, "|---" * (len(FUSIONS) + 1) + "|"]
    # every row reads the frozen perception; the supervised perception itself (trained from
    # scratch, `none`) is its own row
    kinds = [(algo, algo, True) for algo in ALGOS] + [("supervised", "perception", False)]
    for algo, label, frozen in kinds:
        cells = []
        for fusion in FUSIONS:
            found = [
                r
                for r in rows
                if r["algo"] == algo
                and r["fusion"].split("/")[0] == fusion
                and r["backbone"].endswith("/frozen") == frozen
            ]
            cells.append(
                " / ".join(
                    f"{_cell(r['success'])}, {_cell(r['route_progress'], False)}"
                    + (
                        f" (seeds {','.join(map(str, r['train_seeds']))})"
                        if r["train_seeds"] != [0]
                        else ""
                    )
                    for r in found
                )
                or "-"
            )
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    refs = {r["policy"]: r for r in rows if r["algo"] in ("expert", "straight")}
    lines.append("")
    lines.append(
        "References: "
        + "; ".join(
            f"{name} {_cell(r['success'])}, {_cell(r['route_progress'], False)}"
            for name, r in sorted(refs.items())
        )
    )
    return lines


def offline() -> list[str]:
    """The supervised runs' offline table, one row per backbone, fusion and seed."""
    lines = [
        "| run | accuracy | top-2 | safe | safe@2m |",
        "|---|---|---|---|---|",
    ]
    for path in sorted((ROOT / "offline").glob("*/eval_test.json")):
        d = json.loads(path.read_text())
        cells = [
            f"{d[k]:.3f} [{d['intervals'][k][0]:.3f}, {d['intervals'][k][1]:.3f}]"
            for k in ("accuracy", "top2_accuracy", "safe", "safe2m")
        ]
        lines.append(f"| {path.parent.name} | " + " | ".join(cells) + " |")
    return lines


if __name__ == "__main__":
    out = ROOT / "tables"
    out.mkdir(exist_ok=True)
    tables = {
        f"{task}-{backbone}": closed_loop(task, backbone)
        for backbone in ("direct-rgb", "two-stage")
        for task in ("route", "roam")
    }
    tables["offline"] = offline()
    for name, table in tables.items():
        if table:
            text = "\n".join(table) + "\n"
            (out / f"{name}.md").write_text(text)
            print(text)
