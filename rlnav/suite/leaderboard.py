"""``rlnav leaderboard RESULTS``: a suite's policies ranked, a query over its episode store.

One row per policy (algo, backbone and mode, fusion and frames, recipe), training seeds pooled,
per family and task: success and the other closed-loop metrics, each an estimate with its 95%
bootstrap interval over test worlds and training seeds (:func:`rlnav.eval.summary.summarise`),
ranked by ``--metric`` (fewer collisions rank higher). Beside the rows: each policy's
interquartile mean of success over (training seed, family) scores with rliable's stratified
bootstrap interval, and the suite's ``compare`` questions answered on the same episodes (a
paired bootstrap of the difference, and rliable's probability of improvement over seeds and
families; :mod:`rlnav.eval.aggregates`). Written as ``leaderboard.md``, ``leaderboard.csv``
and ``leaderboard.json`` beside the store.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.files import atomic_write, read_json
from rlnav.eval.aggregates import paired_difference, probability_of_improvement, stratified_iqm
from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.eval.summary import LABELS, cell, separated_pairs, summarise
from rlnav.suite.store import EpisodeStore
from rlnav.world.config import ConfigError

LOWER_IS_BETTER = frozenset({"collisions_per_100m", "distance_m"})
PAIRED_METRICS = ("success", "route_progress")
MD_METRICS = ("success", "route_progress", "spl", "collisions_per_100m", "mean_clearance_m")


def read_plan(results: Path) -> dict[str, Any]:
    """The plan record ``rlnav suite`` wrote into ``results`` (its policies and specs)."""
    from rlnav.suite.execute import PLAN_FILE

    path = Path(results) / PLAN_FILE
    if not path.is_file():
        raise ConfigError(f"{path}: no such file; run `rlnav suite SUITE.yaml` first")
    record = read_json(path, ConfigError)
    for key in ("protocol", "specs", "policies"):
        if not isinstance(record, dict) or key not in record:
            raise ConfigError(f"{path}: key {key!r} missing; not a suite's plan record")
    return record


def suite_episodes(
    record: dict[str, Any],
    store: EpisodeStore,
    metric: str = "success",
    family: str | None = None,
    task: str | None = None,
) -> list[EpisodeRecord]:
    """Every episode of the plan ``record``'s policies on its protocol (of ``family`` only when
    given), as the store holds them; a ConfigError if the store lacks any or an option names
    what the suite did not fly."""
    if metric not in LABELS:
        raise ConfigError(f"--metric {metric}: expected one of {', '.join(LABELS)}")
    protocol = record["protocol"]
    if family is not None and family not in record["specs"]:
        raise ConfigError(f"--family {family}: the suite flew {', '.join(record['specs'])}")
    if task is not None and task != protocol["task"]:
        raise ConfigError(f"--task {task}: the suite flew the {protocol['task']} task")
    n = int(protocol["episodes"])
    sids = [sid for fam, sid in record["specs"].items() if family in (None, fam)]
    episodes: list[EpisodeRecord] = []
    for p in record["policies"]:
        # the plan names each policy: an episode flown for another suite (an included one,
        # where the label's tag may differ) is shown under this suite's label
        label, recipe = p.get("label"), (p.get("key") or {}).get("recipe")
        episodes += [
            dataclasses.replace(e, policy=label or e.policy, recipe=recipe or e.recipe)
            for e in store.records([(p["policy_id"], sid, n) for sid in sids])
        ]
    expected = len(record["policies"]) * len(sids) * n
    if len(episodes) != expected:
        raise ConfigError(
            f"{store.root}: holds {len(episodes)} of the {expected} episodes the "
            "plan names; run `rlnav suite` again to fly the rest"
        )
    return episodes


def leaderboard_rows(
    record: dict[str, Any],
    store: EpisodeStore,
    metric: str = "success",
    family: str | None = None,
    task: str | None = None,
    n_boot: int = 2000,
) -> list[dict[str, Any]]:
    """The ranked rows (see module doc) of the plan ``record``'s policies on its protocol's
    episodes, as the store holds them."""
    return ranked(suite_episodes(record, store, metric, family, task), metric, n_boot)


def ranked(
    episodes: Sequence[EpisodeRecord], metric: str = "success", n_boot: int = 2000
) -> list[dict[str, Any]]:
    """:func:`rlnav.eval.summary.summarise` of ``episodes``, ranked per family and task."""
    rows = summarise(episodes, n_boot=n_boot)
    sign = 1.0 if metric in LOWER_IS_BETTER else -1.0
    rows.sort(
        key=lambda r: (
            r["family"],
            r["task"],
            sign * r[metric][0],
            -r["route_progress"][0],
            r["policy"],
        )
    )
    rank, last = 0, None
    for r in rows:
        rank = rank + 1 if (r["family"], r["task"]) == last else 1
        last = (r["family"], r["task"])
        r["rank"] = rank
    return rows


def score_matrix(
    episodes: Sequence[EpisodeRecord], policy: str, families: Sequence[str], metric: str = "success"
) -> np.ndarray:
    """A policy's (training seeds, families) matrix of its mean ``metric`` per seed and family."""
    sel = [e for e in episodes if e.policy == policy]
    seeds = sorted({e.train_seed for e in sel})
    out = np.zeros((len(seeds), len(families)))
    for i, seed in enumerate(seeds):
        for j, family in enumerate(families):
            values = [
                float(getattr(e, metric))
                for e in sel
                if e.train_seed == seed and e.family == family
            ]
            out[i, j] = np.mean(values) if values else np.nan
    return out


def aggregates(
    episodes: Sequence[EpisodeRecord], families: Sequence[str], n_boot: int = 2000
) -> list[dict[str, Any]]:
    """Per policy: the IQM of its (seed, family) success rates with the stratified bootstrap
    interval, and their plain mean; best IQM first."""
    out = []
    for policy in sorted({e.policy for e in episodes}):
        scores = score_matrix(episodes, policy, families)
        out.append(
            {
                "policy": policy,
                "runs": int(scores.shape[0]),
                "iqm_success": list(stratified_iqm(scores, n_boot)),
                "mean_success": float(np.mean(scores)),
            }
        )
    return sorted(out, key=lambda r: (-r["iqm_success"][0], r["policy"]))


def comparisons(
    episodes: Sequence[EpisodeRecord], record: dict[str, Any], n_boot: int = 2000
) -> list[dict[str, Any]]:
    """The suite's ``compare`` questions: per family, A - B in success and route progress on
    the same episodes (paired bootstrap), and P(A > B) over seeds and families."""
    labels = {e.policy for e in episodes}
    families = list(record["specs"])
    out = []
    for question in record.get("compare", []):
        a, b = question["a"], question["b"]
        for side in (a, b):
            if side not in labels:
                raise ConfigError(
                    f"compare {question['name']!r}: no policy labelled {side!r} "
                    f"in the leaderboard ({', '.join(sorted(labels))})"
                )
        entry: dict[str, Any] = {"name": question["name"], "a": a, "b": b, "families": {}}
        for family in families:
            ra = [e for e in episodes if e.policy == a and e.family == family]
            rb = [e for e in episodes if e.policy == b and e.family == family]
            if not ra or not rb:
                continue
            entry["families"][family] = {
                m: list(paired_difference(ra, rb, m, n_boot)) for m in PAIRED_METRICS
            }
        entry["p_improvement_success"] = probability_of_improvement(
            score_matrix(episodes, a, families), score_matrix(episodes, b, families)
        )
        out.append(entry)
    return out


def markdown(
    rows: Sequence[dict[str, Any]],
    record: dict[str, Any],
    metric: str,
    aggregate: Sequence[dict[str, Any]] = (),
    compared: Sequence[dict[str, Any]] = (),
) -> str:
    """The leaderboard as Markdown: one table per family and task, then the separated pairs."""
    p = record["protocol"]
    lines = [
        f"Leaderboard of suite `{record.get('suite', '?')}` (`{record.get('command', '')}`):"
        f" {p['episodes']} {p['split']} episodes per family from seed {p['seed']}, ranked "
        f"by {LABELS[metric][0]}; each cell: estimate [95% bootstrap interval over test "
        "worlds and training seeds].",
        "",
    ]
    for family, task in dict.fromkeys((r["family"], r["task"]) for r in rows):
        head = ["rank", "policy", "seeds", "episodes", *(LABELS[m][0] for m in MD_METRICS)]
        lines += [
            f"**{family}** ({task})",
            "",
            "| " + " | ".join(head) + " |",
            "|" + "---|" * len(head),
        ]
        for r in rows:
            if (r["family"], r["task"]) != (family, task):
                continue
            cells = [
                str(r["rank"]),
                r["policy"],
                str(len(r["train_seeds"]) or "-"),
                str(r["episodes"]),
                *(cell(r[m], LABELS[m][1]) for m in MD_METRICS),
            ]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if aggregate:
        lines += [
            "**Across families**: interquartile mean (IQM) of success over (training seed, "
            "family) scores [95% stratified bootstrap interval], as rliable defines it",
            "",
            "| policy | runs | IQM success | mean success |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['policy']} | {r['runs']} | {cell(r['iqm_success'], 2)} | "
            f"{r['mean_success']:.2f} |"
            for r in aggregate
        ]
        lines.append("")
    for c in compared:
        lines += [
            f"**{c['name']}**: {c['a']} minus {c['b']} on the same episodes [95% paired "
            f"bootstrap interval]; P({c['a']} > {c['b']}) over seeds and families "
            f"{c['p_improvement_success']:.2f}",
            "",
        ]
        for family, diffs in c["families"].items():
            said = "; ".join(
                f"{LABELS[m][0]} {cell(v, 2)}"
                + (
                    " (excludes 0: a difference)"
                    if v[1] > 0 or v[2] < 0
                    else " (0 inside: not a finding)"
                )
                for m, v in diffs.items()
            )
            lines.append(f"- {family}: {said}")
        lines.append("")
    learned = [r for r in rows if r["train_seeds"]]  # the reference policies' pairs left out
    pairs = separated_pairs(learned)
    lines += [
        "Differences between trained policies outside the intervals (the two separate 95% "
        "intervals do not overlap; `leaderboard.json` lists every pair, references "
        "included):",
        "",
    ]
    lines += [f"- {t}" for t in pairs] or ["- none"]
    lines += ["", "Every other difference lies inside the intervals and is not a finding."]
    return "\n".join(lines) + "\n"


def csv_text(rows: Sequence[dict[str, Any]]) -> str:
    """One line per row: identity, then each metric's estimate, low and high."""
    buf = io.StringIO()
    head = [
        "family",
        "task",
        "rank",
        "policy",
        "algo",
        "backbone",
        "fusion",
        "recipe",
        "train_seeds",
        "episodes",
    ]
    metrics = list(LABELS)
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(head + [f"{m}{s}" for m in metrics for s in ("", "_low", "_high")])
    for r in rows:
        ident = [r[k] if k != "train_seeds" else " ".join(map(str, r[k])) for k in head]
        writer.writerow(ident + [f"{v:.6g}" for m in metrics for v in r[m]])
    return buf.getvalue()


def write_leaderboard(
    results: Path,
    record: dict[str, Any],
    store: EpisodeStore,
    metric: str = "success",
    family: str | None = None,
    task: str | None = None,
) -> list[dict[str, Any]]:
    """``leaderboard.{md,csv,json}`` in ``results``; returns the rows."""
    from rlnav.eval.figures import interval_plot
    from rlnav.sim.viz import finite_json

    episodes = suite_episodes(record, store, metric, family, task)
    rows = ranked(episodes, metric)
    families = [f for f in record["specs"] if family in (None, f)]
    aggregate = aggregates(episodes, families)
    compared = comparisons(episodes, {**record, "specs": {f: record["specs"][f] for f in families}})
    results = Path(results)
    text = markdown(rows, record, metric, aggregate, compared)
    atomic_write(results / "leaderboard.md", text.encode())
    atomic_write(results / "leaderboard.csv", csv_text(rows).encode())
    out = {
        "suite": record.get("suite"),
        "metric": metric,
        "protocol": record["protocol"],
        "rows": rows,
        "aggregates": aggregate,
        "comparisons": compared,
        "separated_pairs": separated_pairs(rows),
    }
    atomic_write(results / "leaderboard.json", finite_json(out, indent=2))
    interval_plot(rows, results / "success.png")
    return rows


def print_leaderboard(rows: Sequence[dict[str, Any]], console: Any) -> None:
    """The leaderboard's main columns as a rich table."""
    from rich.table import Table

    table = Table(title="leaderboard (95% intervals over worlds and training seeds)")
    for col in ("family", "rank", "policy", "n", "success", "progress", "coll/100m"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["family"],
            str(r["rank"]),
            r["policy"],
            str(r["episodes"]),
            cell(r["success"], 2),
            cell(r["route_progress"], 2),
            cell(r["collisions_per_100m"], 1),
        )
    console.print(table)
