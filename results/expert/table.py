"""Write docs/evaluation.md's expert table from results/expert/ (run from the repository root):

    python results/expert/table.py

One row per family and privileged policy: success on train and test worlds, SPL on test
worlds (route task), and the roam task's distance and success on test worlds, each
estimate [95% interval] as `rlnav eval` wrote it in ``results/expert/SPLIT-TASK/summary.json``.
Writes ``results/expert/table.md`` and prints it.
"""

import json
from pathlib import Path

ROOT = Path("results/expert")
FAMILIES = ("corridor", "office", "clutter", "mixed")
POLICIES = ("expert", "route-follower")
COLUMNS = (  # (header, split-task folder, metric, digits)
    ("train worlds: success", "train-route", "success", 2),
    ("test worlds: success", "test-route", "success", 2),
    ("test: SPL", "test-route", "spl", 2),
    ("roam (test): distance m", "test-roam", "distance_m", 1),
    ("roam (test): success", "test-roam", "success", 2),
)


def _rows(folder: str) -> dict[tuple[str, str], dict]:
    summary = json.loads((ROOT / folder / "summary.json").read_text())["summary"]
    return {(r["family"], r["policy"]): r for r in summary}


def table() -> str:
    """The table as Markdown (see module doc)."""
    found = {folder: _rows(folder) for _, folder, _, _ in COLUMNS}
    lines = [
        "| family | policy | " + " | ".join(c[0] for c in COLUMNS) + " |",
        "|---|---|" + "---|" * len(COLUMNS),
    ]
    for family in FAMILIES:
        for policy in POLICIES:
            cells = []
            for _, folder, metric, digits in COLUMNS:
                est, lo, hi = found[folder][(family, policy)][metric]
                cells.append(f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]")
            lines.append(f"| {family} | {policy} | " + " | ".join(cells) + " |")
    episodes = {r["episodes"] for rows in found.values() for r in rows.values()}
    lines += ["", f"{', '.join(map(str, sorted(episodes)))} episodes per family and policy in "
              "each column (`bash results/expert/run.sh`, which also writes this table: "
              "`python results/expert/table.py`)."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    text = table()
    (ROOT / "table.md").write_text(text)
    print(text)
