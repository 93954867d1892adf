"""``rlnav report RESULTS``: one self-contained HTML file of a suite (``RESULTS/report.html``).

Images are embedded (PNG data URIs), nothing is fetched: the file opens offline and can be
mailed or published as it is. It reads result files only, no training code and no datasets:
``plan.json``, ``leaderboard.json``, ``units.json`` and the episode store under ``RESULTS``,
and the run folders' ``config.json``, ``metrics.csv`` / ``evaluations.csv`` that ``plan.json``
names. Sections: the leaderboard (and its IQM and paired comparisons), success with intervals,
learning curves, top-down trajectories of successes and failures with where collisions happen,
the failures by cause (:mod:`rlnav.eval.failures`, also written as ``RESULTS/failures.*``),
and the provenance (every run's resolved settings, seed, versions, git commit, dataset hashes,
machine and wall time; the command that rebuilds the suite), and, where the suite has an
``offline`` protocol, the paper's offline table beside the paper's own numbers with each run's
confusion matrix and example frames (predicted depth and normals, the chosen primitive), from
``RESULTS/offline/`` (:mod:`rlnav.suite.offline`).
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rlnav.core.files import atomic_write, read_json
from rlnav.eval.summary import LABELS, cell
from rlnav.suite.leaderboard import read_plan, suite_episodes
from rlnav.suite.store import EpisodeStore
from rlnav.world.config import ConfigError

STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}
td,th{border:1px solid #ccc;padding:3px 7px;text-align:left}th{background:#f2f2f2}
code,pre{background:#f6f6f6;font-size:12px}pre{padding:.5em;overflow-x:auto}
img{max-width:100%;border:1px solid #eee}details{margin:.3em 0}
"""
# the page checks its own images: the test (and a reader's console) sees a broken one
CHECK = """
window.addEventListener('load', function () {
  var imgs = document.images, bad = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (!imgs[i].complete || imgs[i].naturalWidth === 0) { bad++; }
  }
  document.body.setAttribute('data-images', bad === 0 ? 'ok ' + imgs.length : 'broken ' + bad);
});
"""


def _png(fig: Any) -> str:
    """A matplotlib figure as an ``<img>`` with a PNG data URI (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return _img("figure", buf.getvalue())


def _file_png(path: Path) -> str:
    return _img(path.name, path.read_bytes())


def _img(alt: str, png: bytes) -> str:
    data = base64.b64encode(png).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in head) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows]
    return "\n".join(out) + "</table>"


def _leaderboard(board: dict[str, Any]) -> str:
    metrics = ("success", "route_progress", "spl", "collisions_per_100m", "mean_clearance_m")
    parts = []
    for family, task in dict.fromkeys((r["family"], r["task"]) for r in board["rows"]):
        rows = [r for r in board["rows"] if (r["family"], r["task"]) == (family, task)]
        parts.append(f"<h3>{html.escape(family)} ({html.escape(task)})</h3>")
        parts.append(
            _table(
                ["rank", "policy", "seeds", "episodes", *(LABELS[m][0] for m in metrics)],
                [
                    [
                        r["rank"],
                        r["policy"],
                        len(r["train_seeds"]) or "-",
                        r["episodes"],
                        *(cell(r[m], LABELS[m][1]) for m in metrics),
                    ]
                    for r in rows
                ],
            )
        )
    if board.get("aggregates"):
        parts.append("<h3>Across families: IQM of success (rliable)</h3>")
        parts.append(
            _table(
                ["policy", "runs", "IQM success [95%]", "mean success"],
                [
                    [a["policy"], a["runs"], cell(a["iqm_success"], 2), f"{a['mean_success']:.2f}"]
                    for a in board["aggregates"]
                ],
            )
        )
    for c in board.get("comparisons", []):
        parts.append(
            f"<h3>{html.escape(c['name'])}: {html.escape(c['a'])} minus "
            f"{html.escape(c['b'])}, paired on the same episodes</h3>"
        )
        rows = [
            [f, *(cell(d[m], 2) for m in ("success", "route_progress"))]
            for f, d in c["families"].items()
        ]
        parts.append(
            _table(["family", "success difference [95%]", "progress difference [95%]"], rows)
        )
        parts.append(
            f"<p>P({html.escape(c['a'])} &gt; {html.escape(c['b'])}) over seeds and "
            f"families: {c['p_improvement_success']:.2f}</p>"
        )
    return "\n".join(parts)


def _success_figure(board: dict[str, Any]) -> str:
    """rlnav eval's interval figure (success and route progress) of the leaderboard's rows."""
    import tempfile

    from rlnav.eval.figures import interval_plot

    with tempfile.TemporaryDirectory() as tmp:
        return _file_png(interval_plot(board["rows"], Path(tmp) / "success.png"))


def _curves(plan: dict[str, Any]) -> str:
    """Learning curves: validation score per epoch (supervised, ``metrics.csv``) or success
    per step (PPO and BC, ``evaluations.csv``), one line per run, by policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels: dict[str, list[tuple[str, list[float], list[float]]]] = {}
    for p in plan["policies"]:
        run = Path(p["target"])
        for name, xkey, ykey in (
            ("evaluations.csv", "timesteps", "success"),
            ("evaluations.csv", "step", "success"),
            ("metrics.csv", "epoch", "val_score"),
        ):
            path = run / name
            if not path.is_file():
                continue
            with path.open() as f:
                rows = list(csv.DictReader(f))
            if not rows or xkey not in rows[0] or ykey not in rows[0]:
                continue
            xs = [float(r[xkey]) for r in rows]
            ys = [float(r[ykey]) for r in rows]
            panels.setdefault(f"{p['label']} ({ykey} / {xkey})", []).append(
                (f"seed {p['key']['seed']}", xs, ys)
            )
            break
    if not panels:
        return "<p>No learning curves: the suite has no trained runs.</p>"
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3), squeeze=False)
    for ax, (title, lines) in zip(axes[0], sorted(panels.items()), strict=True):
        for label, xs, ys in lines:
            ax.plot(xs, ys, marker=".", label=label)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    return _png(fig)


def _trajectories(results: Path, episodes: Sequence[Any]) -> str:
    """Top-down trajectories of the first episodes (rlnav eval's figure), and the places where
    every collision of every policy happened."""
    import tempfile

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rlnav.eval.figures import trajectories_figure

    parts = []
    with tempfile.TemporaryDirectory() as tmp:
        path = trajectories_figure(list(episodes), Path(tmp) / "trajectories.png")
        parts.append(_file_png(path))
    crashes = [e for e in episodes if e.collided and e.trajectory]
    if crashes:
        fig, axes = plt.subplots(1, len({e.family for e in crashes}), figsize=(9, 3), squeeze=False)
        for ax, family in zip(axes[0], sorted({e.family for e in crashes}), strict=True):
            for policy in sorted({e.policy for e in crashes}):
                pts = [
                    e.trajectory[-1] for e in crashes if e.family == family and e.policy == policy
                ]
                ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=12, label=policy)
            ax.set_title(f"{family}: where collisions happen (every world, metres)", fontsize=9)
            ax.set_aspect("equal")
            ax.legend(fontsize=7)
        parts.append(_png(fig))
    return "\n".join(parts)


def _offline(results: Path) -> str:
    """The paper's table (``offline/table.json``) with the paper's NYUv2 numbers, its figure,
    and each row's confusion matrices and example frames (``offline/figures.json``)."""
    from rlnav.eval.paper_table import COLUMNS, paper_numbers

    folder = results / "offline"
    table = read_json(folder / "table.json", ConfigError)
    figures = read_json(folder / "figures.json", ConfigError)
    paper = paper_numbers()
    rows = []
    for variant, row in table["variants"].items():
        ref = paper.get(variant)
        rows.append([
            variant, len(row["seeds"]), *(f"{row[c][0]:.1f} ± {row[c][1]:.1f}" for c in COLUMNS),
            f"{ref['accuracy']:.1f} / {ref['top2_accuracy']:.1f} / {ref['safe']:.1f}"
            if ref else "-",
        ])
    parts = [
        f"<p>Every supervised run and the random baseline on {row['frames']} cost-labelled "
        "test frames (worlds no run trained in); mean ± the 95% Student-t half width over "
        "seeds, in %.</p>",
        _table(["variant", "seeds", "accuracy", "top-2", "safe", "safe@2m",
                "paper (NYUv2): acc / top-2 / safe"], rows),
        _file_png(folder / "table.png"),
    ]
    for variant, named in figures.items():
        # the first seed's figures (the others are in offline/): a page of every seed's grew
        # to megabytes
        first = min(int(key.split()[1]) for key in named)
        parts.append(f"<h3>{html.escape(variant)}, seed {first}</h3>")
        parts += [
            _file_png(folder / name)
            for key, name in sorted(named.items())
            if int(key.split()[1]) == first
        ]
    return "\n".join(parts)


def _failures(results: Path, episodes: Sequence[Any]) -> str:
    """Each policy's failed episodes by cause (what it touched, a lost route or a timeout) per
    family, and the route progress at which they failed; written beside the report as
    ``failures.*``."""
    from rlnav.eval.failures import CAUSES, write_failures

    paths = write_failures(episodes, results)
    rows = read_json(paths["json"], ConfigError)
    table = _table(
        ["family", "policy", "failed", *CAUSES, "progress at failure"],
        [
            [r["family"], r["policy"], f"{r['failures']}/{r['episodes']}",
             *(r["causes"][c] for c in CAUSES),
             "-" if r["progress_at_failure"] is None else f"{r['progress_at_failure']:.2f}"]
            for r in rows
        ],
    )
    crashes = []
    listed = results / "crashes" / "crashes.json"
    if listed.is_file():
        crashes.append(
            "<h3>Before a collision</h3><p>The first collision in each family of each algo's "
            "best run, flown again: the last decisions with the primitive chosen, the true and "
            "(two-stage) predicted depth, the contact and the flight from above.</p>"
        )
        for c in read_json(listed, ConfigError):
            crashes.append(_file_png(results / "crashes" / c["figure"]))
    return (
        "<p>A collision's cause is what the robot touched where its flight stopped (the world "
        "generated again from the episode's seed): a wall's face, a wall's free corner (a door "
        "frame, an opening's edge), a box or a pillar; an episode that neither succeeded nor "
        "collided ran out of steps.</p>" + table + _file_png(paths["png"]) + "".join(crashes)
    )


def _provenance(plan: dict[str, Any], units: dict[str, Any]) -> str:
    rows, details = [], []
    for p in plan["policies"]:
        run = Path(p["target"])
        config = run / "config.json"
        if not config.is_file():
            rows.append([p["label"], "reference", "-", "-", "-", "-"])
            continue
        record = read_json(config, ConfigError)
        unit = units.get(run.name, {})
        datasets = record.get("datasets") or {}
        digests = ", ".join(
            f"{k}: {str(v.get('content_sha256', v.get('hash', '-')))[:12]}"
            for k, v in datasets.items()
            if isinstance(v, dict)
        )
        machine = record.get("machine") or {}
        rows.append(
            [
                p["label"],
                f"seed {record.get('seed')}",
                str(record.get("git_commit", "-"))[:10],
                digests or "-",
                f"{machine.get('cpu_model', '?')}, {machine.get('torch_threads', '?')} threads",
                f"{unit.get('seconds', 0) / 60:.1f} min" if unit else "-",
            ]
        )
        details.append(
            f"<details><summary>{html.escape(p['label'])} seed {record.get('seed')}: "
            f"settings</summary><pre>{html.escape(json.dumps(record.get('recipe'), indent=1))}"
            f"</pre><p><code>{html.escape(str(record.get('command', '')))}</code></p></details>"
        )
    versions = plan.get("versions", {})
    out = [_table(["policy", "seed", "git commit", "data (sha256)", "machine", "wall time"], rows)]
    out += details
    out.append("<h3>Package versions</h3>")
    out.append(_table(["package", "version"], sorted(versions.items())))
    return "\n".join(out)


def write_report(results: Path) -> Path:
    """``RESULTS/report.html`` (see module doc)."""
    results = Path(results)
    plan = read_plan(results)
    board_path = results / "leaderboard.json"
    if not board_path.is_file():
        raise ConfigError(f"{board_path}: no such file; run `rlnav suite` or `rlnav leaderboard`")
    board = read_json(board_path, ConfigError, max_bytes=64 << 20)
    units_path = results / "units.json"
    units = read_json(units_path, ConfigError) if units_path.is_file() else {}
    n = int(plan["protocol"]["episodes"])
    episodes = suite_episodes(plan, EpisodeStore(results / "episodes"))
    p = plan["protocol"]
    body = [
        f"<h1>Suite {html.escape(str(plan.get('suite')))}</h1>",
        f"<p>{n} {html.escape(p['split'])} episodes per family ({', '.join(plan['specs'])}), "
        f"task {html.escape(p['task'])}, from seed {p['seed']}; every cell an estimate with its "
        "95% bootstrap interval over test worlds and training seeds. Rebuilt by "
        f"<code>{html.escape(str(plan.get('command', '')))}</code> from a clean checkout of "
        f"commit <code>{html.escape(str(plan.get('git_commit', '?')))}</code>.</p>",
        "<h2>Leaderboard</h2>",
        _leaderboard(board),
        _success_figure(board),
        "<h2>Learning curves</h2>",
        _curves(plan),
        "<h2>Trajectories</h2>",
        _trajectories(results, episodes),
        "<h2>Where policies fail</h2>",
        _failures(results, episodes),
        *(
            ["<h2>Offline: the paper's table</h2>", _offline(results)]
            if (results / "offline" / "table.json").is_file()
            else []
        ),
        "<h2>Provenance</h2>",
        _provenance(plan, units),
    ]
    page = (
        f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>rlnav suite '
        f"{html.escape(str(plan.get('suite')))}</title><style>{STYLE}</style>"
        f"<script>{CHECK}</script></head><body>{''.join(body)}</body></html>\n"
    )
    out = results / "report.html"
    atomic_write(out, page.encode())
    return out
