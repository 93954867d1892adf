"""A suite's offline results (``RESULTS/offline/``): the paper's table from its ``offline`` units.

Each supervised run and each random seed was evaluated by ``rlnav eval-offline`` on the suite's
test frames (:mod:`rlnav.suite.plan`); this gathers their ``eval_test.json`` into the paper's
table (``table.md``, ``table.json``, ``table.png``, as ``rlnav paper-table`` writes) and copies
each run's confusion matrix and example frames (predicted depth and normals, the chosen and the
labelled primitive) beside it, named by the row, so the report reads result files only.

A row is a backbone (and fusion) with one recipe, its seeds pooled: two recipes of one backbone
(another goal weight, more epochs, a frozen head beside the run it reads) are two rows, each
named by its leaderboard row less the algo (``direct-rgb/frozen +none/3``, ``direct-rgb
+none/3 [perception]``), or by its recipe identity where the unit does not carry that row.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

from rlnav.core.files import atomic_write
from rlnav.eval.paper_table import read_eval_result, write_table
from rlnav.suite.plan import Plan, Unit

OFFLINE_DIR = "offline"
FIGURES = ("confusion", "examples")


def write_offline(plan: Plan, results: Path) -> Path | None:
    """The offline table and figures of ``plan``'s finished offline units in
    ``results/offline/``; None where the suite has no offline protocol."""
    units = [u for u in plan.offline if u.finished()]
    if not units:
        return None
    out = Path(results) / OFFLINE_DIR
    groups: dict[tuple[str, str], list[tuple[Unit, dict[str, Any]]]] = {}
    for unit in units:
        result = read_eval_result(unit.folder / "eval_test.json")
        groups.setdefault((result["variant"], unit.recipe), []).append((unit, result))
    recipes: dict[str, set[str]] = {}
    for variant, recipe in groups:
        recipes.setdefault(variant, set()).add(recipe)
    names = {
        key: key[0] if len(recipes[key[0]]) == 1 else _row_name(*key, members)
        for key, members in groups.items()
    }
    if len(set(names.values())) < len(names):  # before anything of the old table is removed
        raise ValueError(f"offline rows of two recipes share a name: {sorted(names.values())}")
    rows: dict[str, list[dict[str, Any]]] = {}
    figures: dict[str, dict[str, str]] = {}
    if out.is_dir():
        shutil.rmtree(out)  # a table of what the suite holds now, no stale figure
    out.mkdir(parents=True)
    for key, members in groups.items():
        name = names[key]
        rows[name] = [r for _, r in sorted(members, key=lambda m: m[1]["seed"])]
        for unit, result in members:
            for figure in FIGURES:
                src = unit.folder / f"{figure}_test.png"
                if src.is_file():
                    stem = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")
                    stem += f"-seed{result['seed']}"
                    dst = out / f"{stem}_{figure}.png"
                    atomic_write(dst, src.read_bytes())
                    figures.setdefault(name, {})[f"seed {result['seed']} {figure}"] = dst.name
    write_table(rows, out)
    atomic_write(out / "figures.json", json.dumps(figures, indent=2, sort_keys=True).encode())
    return out


def _row_name(variant: str, recipe: str, members: list[tuple[Unit, dict[str, Any]]]) -> str:
    """A row among several recipes of ``variant``: its runs' leaderboard row without the algo
    (the same for all its seeds), else ``variant (recipe)``."""
    labels = {unit.row.split(" ", 1)[-1] for unit, _ in members if unit.row}
    return labels.pop() if len(labels) == 1 else f"{variant} ({recipe})"
