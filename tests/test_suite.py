"""``rlnav suite`` and ``rlnav leaderboard`` (issue 26): the suite file's checks, content-addressed
units, the local and Ray executors, a SIGKILL and a restart, the episode store."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console

from rlnav.cli import main
from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.suite.execute import run_suite
from rlnav.suite.plan import resolve
from rlnav.suite.spec import load_suite
from rlnav.suite.store import EpisodeStore, StoreError
from rlnav.world.config import ConfigError

QUIET = Console(quiet=True)
TINY_OFFLINE = "{family: corridor, frames: 24, seed: 2}"
TINY_SET = ("{epochs: 1, stage1_epochs: 0, batch_size: 16, features_dim: 16, family: corridor, "
            "train_frames: 32, val_frames: 16}")


def suite_file(folder: Path, seeds: str = "[0]", episodes: int = 4, set_: str = TINY_SET,
               references: str = "[random, straight]", offline: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "suite.yaml"
    path.write_text(f"""name: tiny
references: {references}
runs:
  - algo: supervised
    backbones: [direct-rgb]
    seeds: {seeds}
    set: {set_}
evaluate: {{families: [corridor], episodes: {episodes}}}
""" + (f"offline: {offline}\n" if offline else ""))
    return path


def run(path: Path, work: Path, **kwargs) -> dict:
    return run_suite(resolve(load_suite(path), work), path.parent, console=QUIET, **kwargs)


def rows(results: Path) -> list[dict]:
    """The leaderboard's rows less the measured latencies (the only numbers that may differ)."""
    out = json.loads((results / "leaderboard.json").read_text())["rows"]
    return [{k: v for k, v in r.items() if not k.startswith("latency")} for r in out]


@pytest.fixture(scope="module")
def local_suite(tmp_path_factory):
    """The tiny suite (two references, one supervised run and its offline evaluation) run by
    the local executor."""
    root = tmp_path_factory.mktemp("suite")
    path = suite_file(root / "results", offline=TINY_OFFLINE)
    summary = run(path, root / "work", workers=1)
    return path, root / "work", summary


@pytest.mark.parametrize(("text", "said"), [
    ("name: x\nrunz: []\n", "key 'runz' is not a key of a suite file (did you mean 'runs'?)"),
    ("runs:\n  - {algo: supervised, backbones: [direct-rgb], seeds: [0], set: {epochs: -1}}\n",
     "key 'runs[0].set.epochs' = -1 is out of range"),
    ("runs:\n  - {algo: supervised, backbones: [nope], seeds: [0]}\n",
     "key 'runs[0].backbones' = 'nope' is not valid"),
    ("runs:\n  - {algo: sarsa, backbones: [direct-rgb], seeds: [0]}\n",
     "key 'runs[0].algo' = 'sarsa' is not valid"),
    ("runs:\n  - {algo: ppo, backbones: [direct-rgb], seeds: [0], init_from: supervised}\n",
     "runs[0].init_from = 'supervised': no such runs here (the suite's runs: ppo)"),
    ("runs:\n  - {algo: supervised, backbones: [direct-rgb], seeds: [0], tag: 'a[b]'}\n",
     "key 'runs[0].tag' = 'a[b]' is not valid; expected a short name"),
    ("runs:\n  - {algo: supervised, backbones: [direct-rgb], seeds: [0], tag: goal}\n"
     "  - {algo: ppo, backbones: [direct-rgb], seeds: [0], init_from: supervised}\n",
     "runs[1].init_from = 'supervised': no such runs here (the suite's runs: ppo, "
     "supervised [goal])"),
    ("references: [random]\nevaluate: {episodes: 0}\n", "key 'evaluate.episodes' = 0"),
    ("references: [random]\nthreads: 0\n", "key 'threads' = 0"),
    ("runs:\n  - {algo: bc, backbones: [oracle], seeds: [0], demos: {family: corridor, "
     "episodes: 2, images: [depth, normal]}}\n", "key 'runs[0].demos.images' = ['depth', "
     "'normal']; expected a list of rgb and optionally depth, normal"),
])
def test_a_bad_suite_file_is_one_line_naming_the_file_and_key(tmp_path, capsys, text, said):
    path = tmp_path / "suite.yaml"
    path.write_text(text)
    assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert said in err and str(path) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_failed_unit_is_one_line_and_exit_1(tmp_path, capsys, monkeypatch) -> None:
    """What ``run_suite`` raises when a unit fails (its log named) reaches the user as one
    line, not a traceback."""
    from rlnav.suite import SuiteError

    def failing(*args, **kwargs):
        raise SuiteError("1 unit(s) failed: demos corridor 2: exit 2, see runs/x.log")

    monkeypatch.setattr("rlnav.suite.execute.run_suite", failing)
    path = suite_file(tmp_path / "results")
    assert main(["suite", str(path), "--work", str(tmp_path / "work")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["rlnav: error: 1 unit(s) failed: demos corridor 2: exit 2, see runs/x.log"]


def test_folders_are_named_by_content_and_the_dry_run_lists_them(tmp_path, capsys) -> None:
    path = suite_file(tmp_path / "a")
    first = resolve(load_suite(path), tmp_path / "w1")
    again = resolve(load_suite(path), tmp_path / "w2")
    assert [u.folder.name for u in first.units] == [u.folder.name for u in again.units]
    assert [u.kind for u in first.units] == ["data", "data", "train"]
    other = resolve(load_suite(suite_file(tmp_path / "b", set_=TINY_SET.replace(
        "epochs: 1,", "epochs: 2,"))), tmp_path / "w1")
    # another recipe: another run folder, the same datasets
    assert other.units[2].folder != first.units[2].folder
    assert [u.folder for u in other.units[:2]] == [u.folder for u in first.units[:2]]
    assert first.units[2].needs == (first.units[0].folder, first.units[1].folder)
    assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w1")]) == 0
    said = " ".join(capsys.readouterr().out.split())
    assert "3 units" in said and "to run" in said and "3 policies x 1 families x 4" in said


def test_tags_name_recipes_apart_and_init_from_picks_the_tagged_parent(tmp_path) -> None:
    """Two supervised recipes tagged apart, a PPO run on each (``init_from: 'supervised
    [long]'``): each PPO run reads its own parent; an included suite's identical run is one
    unit; the same run tagged two ways is refused; an ambiguous init_from says to tag."""
    from rlnav.world.config import ConfigError

    long_set = TINY_SET.replace("epochs: 1,", "epochs: 2,")
    ppo = "{total_timesteps: 64, backbone_mode: frozen, features_dim: 16}"
    inner = suite_file(tmp_path / "inner")
    outer = tmp_path / "outer" / "suite.yaml"
    outer.parent.mkdir()
    outer.write_text(f"""include: [../inner/suite.yaml]
runs:
  - {{algo: supervised, backbones: [direct-rgb], seeds: [0], set: {TINY_SET}}}
  - {{algo: supervised, backbones: [direct-rgb], seeds: [0], tag: long, set: {long_set}}}
  - {{algo: ppo, backbones: [direct-rgb], seeds: [0], init_from: supervised, set: {ppo}}}
  - {{algo: ppo, backbones: [direct-rgb], seeds: [0], init_from: "supervised [long]",
     tag: on long, set: {ppo}}}
""")
    spec = load_suite(outer)
    assert spec.includes == (inner.resolve(),)
    plan = resolve(spec, tmp_path / "w")
    sup = {u.tag: u for u in plan.runs if u.algo == "supervised"}
    assert set(sup) == {"", "long"}  # the included run and the outer's first are one
    ppo_runs = {u.tag: u for u in plan.runs if u.algo == "ppo"}
    assert ppo_runs[""].needs[-1] == sup[""].folder
    assert ppo_runs["on long"].needs[-1] == sup["long"].folder
    untagged = resolve(load_suite(inner), tmp_path / "w").runs[0]
    assert untagged.folder == sup[""].folder  # a tag is not part of the run's identity
    outer.write_text(f"""include: [../inner/suite.yaml]
runs:
  - {{algo: supervised, backbones: [direct-rgb], seeds: [0], tag: other, set: {TINY_SET}}}
""")
    with pytest.raises(ConfigError, match=r"tagged '\(no tag\)' there and 'other' here"):
        resolve(load_suite(outer), tmp_path / "w")
    outer.write_text(f"""include: [../inner/suite.yaml]
runs:
  - {{algo: supervised, backbones: [direct-rgb], seeds: [0], set: {long_set}}}
  - {{algo: ppo, backbones: [direct-rgb], seeds: [0], init_from: supervised, set: {ppo}}}
""")
    with pytest.raises(ConfigError, match=r"2 supervised runs .* here \(tag the recipes apart"):
        resolve(load_suite(outer), tmp_path / "w")


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[1] / "results").glob("*/suite.yaml")),
    ids=lambda p: p.parent.name)
def test_every_committed_suite_file_loads_and_resolves(path, tmp_path) -> None:
    """The committed suites (their includes, tags and init_from sources) resolve into units
    without training anything; a run's folder is the same wherever the suite is read from."""
    plan = resolve(load_suite(path), tmp_path / "w")
    assert plan.runs or plan.spec.references
    again = resolve(load_suite(path.resolve()), tmp_path / "w")
    assert [u.folder for u in plan.units] == [u.folder for u in again.units]
    if path.parent.name == "fusion":  # its offline rows: the perception and its frozen heads
        rows = {u.row for u in plan.offline if u.algo == "supervised"}
        assert "supervised direct-rgb +none/3 [perception]" in rows
        assert "supervised direct-rgb/frozen +none/3" in rows


def test_a_comparison_naming_no_policy_of_the_suite_is_refused_before_anything_runs(
        tmp_path, capsys) -> None:
    """The labels a suite's runs will have are known from their recipes: a goal-reading
    supervised run is ``supervised+goal``, a frozen PPO run ``ppo BACKBONE/frozen``, a tag in
    brackets; a compare side that names none of them (nor a reference) is a one-line error
    naming the key, at ``--dry-run`` already (the leaderboard found it only after the
    evaluation, hours in)."""
    path = tmp_path / "s" / "suite.yaml"
    path.parent.mkdir()

    def write(a: str) -> None:
        path.write_text(f"""name: labels
references: [straight]
runs:
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1]
    tag: goal
    set: {{epochs: 1, train_frames: 32, val_frames: 16, goal: true, goal_weight: 1.0}}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1]
    init_from: "supervised [goal]"
    set: {{backbone_mode: frozen, total_timesteps: 64}}
evaluate: {{families: [corridor], episodes: 2}}
compare:
  - {{name: q, a: "{a}", b: straight}}
""")

    for good in ("supervised+goal direct-rgb [goal]", "ppo direct-rgb/frozen", "straight"):
        write(good)
        plan = resolve(load_suite(path), tmp_path / "w")
    # the seeds of a run started from another are one recipe (one row), though each starts
    # from its own seed's folder (the leaderboard tagged them apart by recipe, and the label
    # alone named no row)
    ppo = [u for u in plan.runs if u.algo == "ppo"]
    assert len(ppo) == 2 and ppo[0].recipe == ppo[1].recipe and ppo[0].needs != ppo[1].needs
    write("supervised direct-rgb [goal]")
    with pytest.raises(ConfigError, match=r"compare\[0\]\.a = 'supervised direct-rgb \[goal\]'"):
        resolve(load_suite(path), tmp_path / "w")
    capsys.readouterr()
    assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "supervised+goal direct-rgb [goal]" in err[0], err


def test_the_leaderboard_names_each_policy_as_the_plan_does(tmp_path) -> None:
    """Episodes stored under another label (flown for an included suite) are shown under the
    plan's label and recipe."""
    from rlnav.suite.leaderboard import leaderboard_rows

    store = EpisodeStore(tmp_path / "episodes")
    store.add("p", "s", [_record("old name", i, i % 2 == 0, 0.5) for i in range(4)])
    record = {"protocol": {"episodes": 4, "task": "route", "split": "test", "seed": 0},
              "specs": {"corridor": "s"},
              "policies": [{"policy_id": "p", "label": "new name", "key": {"recipe": "r1"}}]}
    (row,) = leaderboard_rows(record, store)
    assert row["policy"] == "new name" and row["success"][0] == 0.5


@pytest.mark.expensive  # trains and spawns processes
def test_an_including_suite_takes_the_included_stores_episodes(local_suite, tmp_path) -> None:
    """A suite that includes a finished one and adds a tagged recipe flies only the new run's
    episodes: the rest are copied from the included suite's store, and the rows of the
    included policies equal the included suite's."""
    import shutil

    path, shared, _ = local_suite
    work = tmp_path / "work"  # a copy: the other tests count the shared folder's runs
    shutil.copytree(shared, work)
    outer = tmp_path / "outer" / "suite.yaml"
    outer.parent.mkdir()
    longer = TINY_SET.replace("epochs: 1,", "epochs: 2,")
    outer.write_text(f"""name: outer
include: [{path}]
runs:
  - {{algo: supervised, backbones: [direct-rgb], seeds: [0], tag: 2 epochs, set: {longer}}}
evaluate: {{families: [corridor], episodes: 4}}
""")
    summary = run(outer, work, workers=1)
    assert summary["episodes_flown"] == 4 and summary["episodes_stored"] == 12
    got = {r["policy"]: r for r in rows(outer.parent)}
    assert set(got) == {"random", "straight", "supervised direct-rgb",
                        "supervised direct-rgb [2 epochs]"}
    for r in rows(path.parent):
        assert {k: v for k, v in got[r["policy"]].items() if k != "rank"} == {
            k: v for k, v in r.items() if k != "rank"}


@pytest.mark.expensive  # trains and spawns processes
def test_the_local_suite_writes_a_leaderboard_from_its_store(local_suite) -> None:
    path, work, summary = local_suite
    results = path.parent
    assert summary["episodes_flown"] == 3 * 4 and summary["episodes_stored"] == 0
    table = rows(results)
    assert [r["rank"] for r in table] == [1, 2, 3]
    assert {r["policy"] for r in table} == {"random", "straight", "supervised direct-rgb"}
    assert all(r["episodes"] == 4 for r in table)
    success = [r["success"][0] for r in table]
    assert success == sorted(success, reverse=True)  # ranked by success, best first
    csv_lines = (results / "leaderboard.csv").read_text().splitlines()
    assert len(csv_lines) == 4 and csv_lines[0].startswith("family,task,rank,policy")
    assert "| rank | policy |" in (results / "leaderboard.md").read_text()
    assert EpisodeStore(results / "episodes").count() == 12
    (run_folder,) = (work / "runs").iterdir()
    assert json.loads((run_folder / "config.json").read_text())["finished"] is True


@pytest.mark.expensive  # trains and spawns processes
def test_the_suite_writes_the_papers_offline_table_of_its_runs(local_suite) -> None:
    """``offline``: the suite collects test frames, runs ``rlnav eval-offline`` on each
    supervised run and the random baseline, and writes the paper's table from their results,
    with each run's confusion matrix and example frames beside it."""
    path, work, _ = local_suite
    offline = path.parent / "offline"
    table = json.loads((offline / "table.json").read_text())["variants"]
    assert set(table) == {"direct-rgb", "random"}
    (unit,) = [p for p in (work / "offline").iterdir() if p.name.startswith("supervised")]
    result = json.loads((unit / "eval_test.json").read_text())
    assert table["direct-rgb"]["accuracy"] == [100 * result["accuracy"], 0.0]
    assert table["direct-rgb"]["frames"] == 24 and result["data"].endswith(
        next(p.name for p in (work / "data").iterdir() if "-test-24-" in p.name))
    assert (offline / "direct-rgb-seed0_confusion.png").is_file()
    assert (offline / "direct-rgb-seed0_examples.png").is_file()
    assert "| direct-rgb | 1 |" in (offline / "table.md").read_text()
    plan = resolve(load_suite(path), work)
    assert [u.kind for u in plan.units][-2:] == ["offline", "offline"]
    assert all(u.finished() for u in plan.units)


@pytest.mark.expensive  # trains and spawns processes
def test_the_suite_flies_its_runs_first_collision_again_for_the_report(local_suite) -> None:
    """``crashes/``: the run's first collided episode in each family, flown again after the
    evaluation, retraces the stored flight; the report shows its figure."""
    path, _, _ = local_suite
    results = path.parent
    store = EpisodeStore(results / "episodes")
    collided = [e for e in store.records() if e.collided and e.algo == "supervised"]
    crashes = json.loads((results / "crashes" / "crashes.json").read_text())
    assert [(c["policy"], c["family"], c["episode"]) for c in crashes] == [
        ("supervised direct-rgb", "corridor", min(e.episode for e in collided))]
    assert crashes[0]["retraced"] and (results / "crashes" / crashes[0]["figure"]).is_file()
    assert "Before a collision" in (results / "report.html").read_text()


def test_offline_rows_pool_seeds_of_one_recipe_and_part_two_recipes(tmp_path) -> None:
    """A known answer for the offline table's rows: seeds of one recipe pool into one row
    (their mean), two recipes of the same backbone are two rows, never one, each named by its
    runs' leaderboard row where the units carry it, else by its recipe identity."""
    from rlnav.suite.offline import write_offline
    from rlnav.suite.plan import Plan, Unit

    units = []
    frozen = "supervised direct-rgb/frozen +none/3"
    for recipe, seed, acc, row in (("aaaa", 0, 0.5, ""), ("aaaa", 1, 0.7, ""),
                                   ("bbbb", 0, 0.2, ""), ("cccc", 0, 0.4, frozen),
                                   ("cccc", 1, 0.6, frozen)):
        folder = tmp_path / f"{recipe}-{seed}"
        folder.mkdir()
        (folder / "eval_test.json").write_text(json.dumps({
            "variant": "direct-rgb", "seed": seed, "frames": 10, "accuracy": acc,
            "top2_accuracy": acc, "safe": acc, "safe2m": acc}))
        for name in ("confusion_test.png", "examples_test.png"):
            (folder / name).write_bytes(b"png")
        units.append(Unit("offline", "x", folder, (), algo="supervised", backbone="direct-rgb",
                          seed=seed, recipe=recipe, row=row))
    spec = load_suite(suite_file(tmp_path / "s"))
    out = write_offline(Plan(spec, tmp_path, tuple(units)), tmp_path / "results")
    table = json.loads((out / "table.json").read_text())["variants"]
    assert set(table) == {"direct-rgb (aaaa)", "direct-rgb (bbbb)", "direct-rgb/frozen +none/3"}
    assert abs(table["direct-rgb/frozen +none/3"]["accuracy"][0] - 50.0) < 1e-9
    assert table["direct-rgb (aaaa)"]["seeds"] == [0, 1]
    assert abs(table["direct-rgb (aaaa)"]["accuracy"][0] - 60.0) < 1e-9
    assert table["direct-rgb (bbbb)"]["accuracy"] == [20.0, 0.0]
    figures = json.loads((out / "figures.json").read_text())
    assert figures["direct-rgb (aaaa)"]["seed 1 confusion"] == "direct-rgb-aaaa-seed1_confusion.png"


@pytest.mark.expensive  # trains and spawns processes
def test_a_finished_suite_flies_nothing_and_a_new_seed_only_its_episodes(local_suite,
                                                                        tmp_path) -> None:
    path, work, _ = local_suite
    assert run(path, work, workers=1)["episodes_flown"] == 0
    more = suite_file(tmp_path / "results", seeds="[0, 1]")
    for name in ("episodes", "plan.json"):  # the first suite's store, copied
        src = path.parent / name
        subprocess.run(["cp", "-r", str(src), str(more.parent / name)], check=True)
    summary = run(more, work, workers=1)
    assert summary["episodes_flown"] == 4 and summary["episodes_stored"] == 12
    (row,) = [r for r in rows(more.parent) if r["policy"] == "supervised direct-rgb"]
    assert row["train_seeds"] == [0, 1] and row["episodes"] == 8
    longer = suite_file(tmp_path / "results", seeds="[0, 1]", episodes=6)
    summary = run(longer, work, workers=1)
    assert summary["episodes_flown"] == 4 * 2 and summary["episodes_stored"] == 16


@pytest.mark.expensive  # trains and spawns processes
def test_ray_runs_the_same_units_to_the_same_leaderboard(local_suite, tmp_path) -> None:
    """A real local Ray instance, two workers of one thread, a fresh work folder: every unit
    trained again and every episode flown in Ray tasks, the same weights (policy ids) and the
    same rows."""
    import ray

    path, _, _ = local_suite
    other = suite_file(tmp_path / "results")
    try:
        summary = run(other, tmp_path / "work", executor="ray", workers=2)
        # its workers run in this environment, not one Ray made with uv (under `uv run`, as
        # the README's test command runs, Ray packed this folder and ran uv for each worker)
        assert not {"py_executable", "working_dir"} & set(ray.get_runtime_context().runtime_env)
    finally:
        ray.shutdown()
    assert summary["episodes_flown"] == 12 and summary["evaluated_on"] == "ray"
    assert rows(other.parent) == rows(path.parent)
    ids = [json.loads((p / "plan.json").read_text())["policies"] for p in (path.parent,
                                                                             other.parent)]
    assert [p["policy_id"] for p in ids[0]] == [p["policy_id"] for p in ids[1]]


@pytest.mark.expensive  # trains and spawns processes
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_suite_killed_mid_training_finishes_every_run_and_episode_once(tmp_path, sig) -> None:
    """Killed (``SIGKILL``: its units die with it) or terminated (``SIGTERM``, as ``kill`` or
    ``timeout`` send: it stops its running units at once instead of waiting for them to
    finish) mid-training, then run again: every run and episode exactly once."""
    path = suite_file(tmp_path / "results", references="[straight]", set_=TINY_SET.replace(
        "epochs: 1,", "epochs: 15,").replace("train_frames: 32", "train_frames: 64"))
    work = tmp_path / "work"
    cmd = [sys.executable, "-m", "rlnav.cli.child", "suite", str(path), "--work", str(work)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "HF_HUB_OFFLINE": "1"})
    deadline = time.monotonic() + 240
    config = None
    while time.monotonic() < deadline and config is None:
        found = list((work / "runs").glob("*/config.json")) if (work / "runs").exists() else []
        config = found[0] if found else None
        time.sleep(0.2)
    assert config is not None, "the training never started"
    # Killed once its first epoch is logged, 14 to come (a fixed sleep could outlast a tiny
    # training on a fast CPU).
    while time.monotonic() < deadline and not (config.parent / "metrics.csv").exists():
        assert proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(sig)
    assert proc.wait(timeout=120) == (-9 if sig == signal.SIGKILL else 130)
    assert json.loads(config.read_text())["finished"] is False  # stopped mid-training
    time.sleep(1.0)  # the training child follows its parent (PR_SET_PDEATHSIG)
    left = subprocess.run(["pgrep", "-f", str(config.parent)], capture_output=True, text=True)
    assert left.stdout.strip() == "", "a training outlived the suite"
    assert main(["suite", str(path), "--work", str(work)]) == 0
    assert json.loads(config.read_text())["finished"] is True
    assert [p.name for p in (work / "runs").iterdir()] == [config.parent.name]
    store = EpisodeStore(path.parent / "episodes")
    records = store.records()  # raises on an episode stored twice
    assert len(records) == store.count() == 2 * 4
    assert main(["suite", str(path), "--work", str(work)]) == 0
    assert store.count() == 8


def test_units_json_sums_a_units_attempts_but_not_another_makings_time(tmp_path) -> None:
    """``units.json`` sums the attempts of a unit that resumes (its folder was there, left by
    a killed attempt); a unit made from nothing (a clean checkout reading a committed
    ``units.json``) replaces the entry instead of adding another machine's time to it."""
    from rlnav.suite.execute import UNITS_FILE, record_time
    from rlnav.suite.plan import Unit

    results = tmp_path / "results"
    results.mkdir()
    unit = Unit("train", "bc direct-rgb seed 0", tmp_path / "runs" / "bc-seed0-ab12", ())
    (results / UNITS_FILE).write_text(json.dumps(
        {unit.folder.name: {"label": unit.label, "kind": "train", "seconds": 500.0,
                            "attempts": 1, "exit": 0}}))
    record_time(results, unit, 30.0, 0, resumed=False)
    entry = json.loads((results / UNITS_FILE).read_text())[unit.folder.name]
    assert (entry["seconds"], entry["attempts"]) == (30.0, 1)
    record_time(results, unit, 12.5, 0, resumed=True)
    entry = json.loads((results / UNITS_FILE).read_text())[unit.folder.name]
    assert (entry["seconds"], entry["attempts"]) == (42.5, 2)


def test_the_dry_run_estimates_a_unit_by_its_measured_time(tmp_path, capsys) -> None:
    """A unit that the suite's ``units.json`` timed is estimated by that time (a failed
    attempt's entry is not); the others by the model, and the total says how many were timed."""
    from rlnav.suite.estimate import UNITS_FILE, estimate_s, measured_s

    path = suite_file(tmp_path / "results")
    plan = resolve(load_suite(path), tmp_path / "w")
    data, _, run_unit = plan.units
    (path.parent / UNITS_FILE).write_text(json.dumps({
        run_unit.folder.name: {"seconds": 600.0, "exit": 0, "attempts": 1},
        data.folder.name: {"seconds": 900.0, "exit": 1, "attempts": 1},
    }))
    measured = measured_s(plan.spec)
    assert measured == {run_unit.folder.name: 600.0}
    assert estimate_s(run_unit, measured) == 600.0
    assert estimate_s(data, measured) == estimate_s(data) < 60  # the model's, not 900 s
    assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w")]) == 0
    said = " ".join(capsys.readouterr().out.split())
    assert "10.0 min (measured)" in said and "(1 of 3 timed by a previous run's" in said


def test_the_model_times_ppo_that_trains_its_backbone_slower_than_on_a_frozen_one() -> None:
    from rlnav.suite.estimate import PPO_STEPS_S, PPO_TRAINED_STEPS_S, START_S, estimate_s
    from rlnav.suite.plan import Unit

    def ppo(*sets: str) -> Unit:
        argv = ("train", "--algo", "ppo", *[x for s in sets for x in ("--set", s)])
        return Unit("train", "ppo", Path("w/ppo"), argv, algo="ppo")

    assert estimate_s(ppo("total_timesteps=9000", "backbone_mode=frozen")) == pytest.approx(
        START_S + 9000 / PPO_STEPS_S)
    for mode in ("scratch", "finetune"):
        assert estimate_s(ppo(f"backbone_mode={mode}", "total_timesteps=9000")) == pytest.approx(
            START_S + 9000 / PPO_TRAINED_STEPS_S)


def test_the_dry_run_times_a_two_stage_policys_episodes_above_a_direct_rgb_ones(
        tmp_path, capsys) -> None:
    """The closed loop's estimate adds each policy's episodes at its backbone's rate: the tiny
    suite's 2 references and 1 direct-RGB run x 4 episodes on 2 workers, then two-stage."""
    from rlnav.suite.estimate import (
        ONE_NETWORK_EPISODE_S,
        REFERENCE_EPISODE_S,
        TWO_STAGE_EPISODE_S,
        episode_s,
    )

    for backbone, rate in (("two-stage", TWO_STAGE_EPISODE_S), ("direct-rgb",
                                                                 ONE_NETWORK_EPISODE_S)):
        path = suite_file(tmp_path / backbone, episodes=300)
        path.write_text(path.read_text().replace("[direct-rgb]", f"[{backbone}]"))
        plan = resolve(load_suite(path), tmp_path / "w")
        assert episode_s(plan.runs[0]) == rate and episode_s(None) == REFERENCE_EPISODE_S
        assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w"),
                     "--workers", "2"]) == 0
        said = " ".join(capsys.readouterr().out.split())
        minutes = 300 * (2 * REFERENCE_EPISODE_S + rate) / 60 / 2
        assert f"900 episodes about {minutes:.0f} min" in said


def _units(costs: dict[str, float], needs: dict[str, tuple[str, ...]], root: Path):
    from rlnav.suite.plan import Unit

    units = [Unit("offline", name, root / name, ("eval-offline", "--out", str(root / name)),
                  tuple(root / n for n in needs.get(name, ()))) for name in costs]
    return units, {u.folder: costs[u.label] for u in units}


def test_the_schedule_starts_the_longest_ready_unit_first(tmp_path) -> None:
    """On 2 workers, a 10 s unit listed after two 1 s units ends at 10 s when it starts first
    (11 s in the listed order); a unit starts only after those it reads; and ``build_units``
    submits in the same order."""
    from concurrent.futures import Future

    from rlnav.suite.estimate import makespan_s
    from rlnav.suite.execute import build_units
    from rlnav.suite.plan import Plan

    units, cost = _units({"b": 1.0, "c": 1.0, "a": 10.0}, {}, tmp_path)
    assert makespan_s(units, cost, workers=2) == 10.0
    assert makespan_s(units, cost, workers=1) == 12.0
    units, cost = _units({"b": 1.0, "a": 10.0, "d": 5.0}, {"d": ("b",)}, tmp_path)
    assert makespan_s(units, cost, workers=2) == 10.0  # d starts when b ends, at 1 s
    assert makespan_s(units, cost, workers=2, finished=[tmp_path / "a"]) == 6.0
    units, cost = _units({"b": 1.0, "a": 10.0, "d": 5.0}, {"b": ("a",), "d": ("x",)}, tmp_path)
    assert makespan_s(units, cost, workers=2) == 11.0  # d waits on what never ends: left out

    started: list[str] = []

    class Recorder:  # runs each unit at once: it writes what an offline unit leaves
        workers = 1

        def submit(self, argv, log, threads) -> Future[int]:
            out = Path(argv[argv.index("--out") + 1])
            out.mkdir(parents=True)
            (out / "examples_test.png").write_bytes(b"")
            started.append(out.name)
            future: Future[int] = Future()
            future.set_result(0)
            return future

    units, cost = _units({"b": 1.0}, {}, tmp_path)
    assert makespan_s(units, cost, 2, running_left={tmp_path / "x": 10.0}) == 10.0
    assert makespan_s(units, cost, 1, running_left={tmp_path / "x": 10.0}) == 11.0

    units, _ = _units({"b": 1.0, "c": 1.0, "a": 10.0, "d": 5.0}, {"d": ("c",)}, tmp_path / "w")
    spec = load_suite(suite_file(tmp_path / "results"))
    (tmp_path / "results" / "units.json").write_text(json.dumps(
        {name: {"seconds": s, "exit": 0} for name, s in [("a", 600), ("b", 60), ("c", 120),
                                                          ("d", 300)]}))
    plan = Plan(spec, tmp_path / "w", tuple(units))
    out = io.StringIO()
    build_units(plan, Recorder(), 1, Console(file=out, width=300), tmp_path / "results")
    assert started == ["a", "c", "d", "b"]  # d (5 min) is ready once c is done, before b (1)
    said = [line.split("; ")[-1] for line in out.getvalue().splitlines() if "done" in line]
    assert said[:3] == ["3 left, about 8.0 min", "2 left, about 6.0 min", "1 left, about 1.0 min"]
    assert "left" not in said[3]  # the last one says nothing is

def _record(policy: str, episode: int, success: bool, progress: float) -> EpisodeRecord:
    return EpisodeRecord(
        family="corridor", task="route", split="test", algo=policy, backbone="-",
        fusion="none", train_seed=-1, policy=policy, episode=episode, world_seed=100 + episode,
        start_seed=episode, success=success, collided=not success, route_progress=progress,
        spl=1.0 if success else 0.0, distance_m=10.0, steps=20, mean_clearance_m=0.5,
        min_clearance_m=0.2, latency_ms_median=1.0, latency_ms_p95=2.0, latencies_ms=[1.0],
        trajectory=[[0.0, 0.0], [1.0, 0.0]])


def test_the_leaderboard_is_the_mean_with_its_bootstrap_interval_on_fixed_numbers(
        tmp_path) -> None:
    import numpy as np

    from rlnav.eval.bootstrap import bootstrap_intervals
    from rlnav.eval.summary import METRICS
    from rlnav.suite.leaderboard import leaderboard_rows

    store = EpisodeStore(tmp_path / "episodes")
    wins = {"a": [1, 1, 1, 0, 1, 1, 0, 1], "b": [0, 1, 0, 0, 1, 0, 0, 0]}
    for pid, seq in wins.items():
        store.add(pid, "s", [_record(pid, i, bool(w), 0.5 + 0.5 * w) for i, w in enumerate(seq)])
    record = {"protocol": {"episodes": 8, "task": "route", "split": "test", "seed": 0},
              "specs": {"corridor": "s"},
              "policies": [{"policy_id": "b"}, {"policy_id": "a"}]}
    table = leaderboard_rows(record, store)
    assert [r["policy"] for r in table] == ["a", "b"] and [r["rank"] for r in table] == [1, 2]
    for r in table:
        seq = np.array(wins[r["policy"]], float)
        assert r["success"][0] == pytest.approx(seq.mean())
        cells = {k: np.full((1, 8), 0.0) for k in ("success", "collided", "route_progress", "spl",
                                                    "distance_m", "mean_clearance_m",
                                                    "min_clearance_m")}
        cells["success"][0], cells["collided"][0] = seq, 1 - seq
        cells["route_progress"][0], cells["spl"][0] = 0.5 + 0.5 * seq, seq
        cells["distance_m"][0], cells["mean_clearance_m"][0] = 10.0, 0.5
        cells["min_clearance_m"][0] = 0.2
        direct = bootstrap_intervals(cells, METRICS, n_boot=2000)
        assert r["success"] == pytest.approx(list(direct["success"]))
    with pytest.raises(StoreError, match="episode 3 is stored already"):
        store.add("a", "s", [_record("a", 3, True, 1.0)])
    record["protocol"]["episodes"] = 9
    with pytest.raises(Exception, match="holds 16 of the 18 episodes"):
        leaderboard_rows(record, store)


def test_iqm_and_probability_of_improvement_match_rliable() -> None:
    """rliable's own functions (a development dependency) on fixed score matrices."""
    import numpy as np
    from rliable import library as rly
    from rliable import metrics

    from rlnav.eval.aggregates import iqm, probability_of_improvement, stratified_iqm

    rng = np.random.default_rng(7)
    x, y = rng.random((5, 3)), rng.random((4, 3))
    x[0, 0] = y[0, 0]  # a tie counts a half
    assert iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert probability_of_improvement(x, y) == pytest.approx(
        metrics.probability_of_improvement(x, y))
    assert iqm(np.array([[0.0, 1.0, 2.0, 3.0]])) == pytest.approx(1.5)  # 25% cut each end
    est, low, high = stratified_iqm(x, n_boot=2000)
    theirs = rly.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]),
                                        reps=2000)[1]["x"][:, 0]
    assert low <= est <= high and low == pytest.approx(theirs[0], abs=0.05)
    assert high == pytest.approx(theirs[1], abs=0.05)


def test_a_paired_difference_is_narrower_than_two_separate_intervals() -> None:
    """Two policies that differ by one episode in eight: paired, the difference's interval is
    [0, 0.25] or so and never negative; the two separate success intervals overlap widely."""
    import numpy as np

    from rlnav.eval.aggregates import paired_difference
    from rlnav.eval.bootstrap import bootstrap_interval, mean_of

    hard = [1, 0, 1, 0, 1, 0, 1, 1]
    better = [1, 1, 1, 0, 1, 0, 1, 1]  # one more success, on episode 1
    a = [_record("a", i, bool(w), 0.5) for i, w in enumerate(better)]
    b = [_record("b", i, bool(w), 0.5) for i, w in enumerate(hard)]
    est, low, high = paired_difference(a, b, "success")
    assert est == pytest.approx(1 / 8) and low >= 0.0 and high <= 0.5
    sep_a = bootstrap_interval({"success": np.array([better], float)}, mean_of("success"))
    sep_b = bootstrap_interval({"success": np.array([hard], float)}, mean_of("success"))
    assert sep_a[1] < sep_b[2]  # the separate intervals overlap: "no finding" without pairing
    with pytest.raises(ValueError, match="same episodes"):
        paired_difference(a[:-1], b, "success")


@pytest.mark.expensive  # trains and spawns processes
def test_the_report_opens_in_headless_chromium_with_its_images_and_no_console_errors(
        local_suite) -> None:
    """``rlnav suite`` wrote ``report.html``; Chromium (Debian's, which .ci/run installs) loads
    it offline: the leaderboard is there, every image decodes, the console stays silent."""
    import shutil

    path, _, _ = local_suite
    report = path.parent / "report.html"
    assert report.is_file() and "http" not in report.read_text().replace(
        "http-equiv", "")  # nothing fetched: images are data URIs
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    done = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
         "--v=0", "--virtual-time-budget=5000", "--dump-dom", report.as_uri()],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-1000:]
    dom = done.stdout
    assert "<h2>Leaderboard</h2>" in dom and "supervised direct-rgb" in dom
    assert "<h2>Offline: the paper's table</h2>" in dom and "direct-rgb-seed0_confusion" in dom
    assert "<h2>Where policies fail</h2>" in dom and (path.parent / "failures.md").is_file()
    images = dom.count("<img ")
    assert images >= 3 and f'data-images="ok {images}"' in dom
    assert ":CONSOLE" not in done.stderr, [ln for ln in done.stderr.splitlines() if "CONSOLE" in ln]
    assert main(["report", str(path.parent)]) == 0
