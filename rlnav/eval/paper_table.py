"""``rlnav paper-table``: the paper's comparison over training seeds, beside its NYUv2 numbers.

Reads ``eval_test.json`` of every run under a folder (named ``VARIANT-seedS``), and writes
``table.md``, ``table.json`` and ``table.png``: mean and 95% interval (Student's t over seeds)
of accuracy, top-2 accuracy, safe and safe@2m per variant.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy import stats

from rlnav.core.files import atomic_write, read_json
from rlnav.runs.recipe import recipes_dir
from rlnav.sim.viz import save_figure

COLUMNS = ("accuracy", "top2_accuracy", "safe", "safe2m")
ORDER = ("two-stage", "two-stage-depth", "direct-rgb", "random", "oracle")


def interval(values: list[float]) -> tuple[float, float]:
    """(mean, half width of the 95% Student-t interval); half width 0 for one value."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) < 2:
        return float(v.mean()), 0.0
    return float(v.mean()), float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)))


def read_eval_result(path: Path) -> dict[str, Any]:
    """One ``eval_<split>.json`` (written by ``rlnav eval-offline``), checked: a variant name, a
    whole seed and frame count, each column a rate in [0, 1], geometry metrics finite numbers;
    a :class:`~rlnav.runs.schema.RunError` names the file and the key."""
    from rlnav.core.json_values import is_finite, is_whole
    from rlnav.runs.schema import RunError

    result = read_json(path, RunError)
    if not isinstance(result, dict):
        raise RunError(f"{path}: expected a JSON object (rlnav eval-offline's result)")
    checks: dict[str, tuple[str, Any]] = {
        "variant": ("a name", lambda v: isinstance(v, str) and 0 < len(v) <= 200),
        "seed": ("a whole number", lambda v: is_whole(v, -(2**31), 2**31)),
        "frames": ("a whole number >= 1", lambda v: is_whole(v, 1, 10**12)),
        **{c: ("a rate in [0, 1]", lambda v: is_finite(v) and 0.0 <= v <= 1.0) for c in COLUMNS},
    }
    for key, (expected, ok) in checks.items():
        if key not in result or not ok(result[key]):
            raise RunError(f"{path}: key {key!r} = {result.get(key)!r}; expected {expected}")
    geometry = result.get("geometry", {})
    if not (isinstance(geometry, dict) and all(is_finite(v) for v in geometry.values())):
        raise RunError(f"{path}: key 'geometry' must map metric names to finite numbers")
    return result


def collect_results(runs: Path, split: str = "test") -> dict[str, list[dict[str, Any]]]:
    """Variant -> the eval results of its seeds."""
    out: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(Path(runs).glob(f"*/eval_{split}.json")):
        result = read_eval_result(path)
        out.setdefault(result["variant"], []).append(result)
    return out


def build_table(runs: Path, out: Path, split: str = "test") -> dict[str, Any]:
    """Write the table files of the runs under ``runs``; returns the table as a dict."""
    results = collect_results(runs, split)
    if not results:
        raise FileNotFoundError(f"{runs}: no */eval_{split}.json (run rlnav eval-offline first)")
    return write_table(results, out, split)


def paper_numbers() -> dict[str, Any]:
    """The paper's Table II (NYUv2), variant -> accuracy, top2_accuracy, safe (in %)."""
    return yaml.safe_load((recipes_dir("baselines") / "paper_nyuv2.yaml").read_text())


def write_table(
    results: dict[str, list[dict[str, Any]]], out: Path, split: str = "test"
) -> dict[str, Any]:
    """``table.md``, ``table.json`` and ``table.png`` in ``out`` from variant -> the eval
    results of its seeds (:func:`read_eval_result`'s); returns the table as a dict."""
    paper = paper_numbers()
    variants = [v for v in ORDER if v in results] + sorted(set(results) - set(ORDER))
    table: dict[str, Any] = {"split": split, "variants": {}}
    for v in variants:
        table["variants"][v] = {
            "seeds": sorted(r["seed"] for r in results[v]),
            **{c: interval([100 * r[c] for r in results[v]]) for c in COLUMNS},
            "frames": results[v][0]["frames"],
        }
        geo = [r["geometry"] for r in results[v] if "geometry" in r]
        if geo:
            table["variants"][v]["geometry"] = {k: interval([g[k] for g in geo]) for k in geo[0]}
    lines = [
        "| variant | seeds | accuracy | top-2 accuracy | safe | safe@2m | paper (NYUv2): "
        "acc / top-2 / safe |",
        "|---|---|---|---|---|---|---|",
    ]
    for v, row in table["variants"].items():
        cells = [f"{row[c][0]:.1f} ± {row[c][1]:.1f}" for c in COLUMNS]
        ref = paper.get(v)
        ref_text = (
            f"{ref['accuracy']:.2f} / {ref['top2_accuracy']:.2f} / {ref['safe']:.2f}"
            if ref
            else "—"
        )
        lines.append(f"| {v} | {len(row['seeds'])} | " + " | ".join(cells) + f" | {ref_text} |")
    geo_lines = [
        "",
        "Stage 1 on the test frames (mean ± 95% interval over seeds):",
        "",
        "| variant | abs-rel | RMSE (m) | delta < 1.25 | normal mean (deg) | normal median (deg) |",
        "|---|---|---|---|---|---|",
    ]
    for v, row in table["variants"].items():
        if "geometry" in row:
            g = row["geometry"]
            geo_lines.append(
                f"| {v} | "
                + " | ".join(
                    f"{g[k][0]:.3f} ± {g[k][1]:.3f}" if k in g else "—"
                    for k in (
                        "abs_rel",
                        "rmse_m",
                        "delta_1.25",
                        "normal_mean_deg",
                        "normal_median_deg",
                    )
                )
                + " |"
            )
    has_geometry = any("geometry" in row for row in table["variants"].values())
    text = "\n".join(lines + (geo_lines if has_geometry else [])) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "table.md", text.encode())
    atomic_write(out / "table.json", json.dumps(table, indent=2).encode())
    _plot(table, paper, out / "table.png")
    return table


def _plot(table: dict[str, Any], paper: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = list(table["variants"])
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2), dpi=120, sharey=True)
    for ax, col, title in zip(
        axes, COLUMNS[:3], ("accuracy", "top-2 accuracy", "safe"), strict=True
    ):
        x = np.arange(len(variants))
        means = [table["variants"][v][col][0] for v in variants]
        errs = [table["variants"][v][col][1] for v in variants]
        ax.bar(x - 0.2, means, 0.4, yerr=errs, capsize=3, label="rlnav test worlds")
        ref = [paper.get(v, {}).get(col, np.nan) for v in variants]
        ax.bar(x + 0.2, ref, 0.4, label="paper, NYUv2")
        ax.set_xticks(
            x, [v.replace("two-stage", "2-stage") for v in variants], rotation=30, fontsize=7
        )
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("%")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
