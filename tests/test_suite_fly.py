"""A suite entry's ``fly`` (issue 28): a BC run flown at its last checkpoint instead of its
validation-best one, trained once when two entries fly it both ways."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rich.console import Console

from rlnav.cli import main
from rlnav.suite.execute import run_suite
from rlnav.suite.plan import resolve
from rlnav.suite.spec import load_suite

QUIET = Console(quiet=True)
BC = "{algo: bc, backbones: [direct-rgb], seeds: [0], demos: {family: corridor, episodes: 2}"
TINY_BC = ("{steps: 24, batch_size: 16, eval_freq: 6, eval_episodes: 1, features_dim: 16, "
           "head_hidden: 8, reproducible: false}")


def bc_suite(folder: Path, entries: list[str], episodes: int = 3) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "suite.yaml"
    runs = "".join(f"  - {BC}, set: {TINY_BC}{e}}}\n" for e in entries)
    path.write_text(f"name: fly\nruns:\n{runs}evaluate: {{families: [corridor], "
                    f"episodes: {episodes}}}\n")
    return path


@pytest.mark.parametrize(("entries", "said"), [
    ([", fly: worst"], "key 'runs[0].fly' = 'worst' is not valid; expected best or last"),
    ([", fly: last", ""], "flown best and last under one tag '(no tag)'; tag the two"),
    ([", fly: last, tag: x", ", fly: best, tag: x"], "flown best and last under one tag 'x'"),
])
def test_a_bad_fly_entry_is_one_line_naming_the_key(tmp_path, capsys, entries, said) -> None:
    path = bc_suite(tmp_path / "s", entries)
    assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert said in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


@pytest.mark.parametrize(("text", "said"), [
    ("runs:\n  - {algo: supervised, backbones: [direct-rgb], seeds: [0], fly: last}\n",
     "key 'runs[0].fly' = 'last': only bc runs keep a last checkpoint"),
    (f"runs:\n  - {BC}, fly: last, tag: final}}\n"
     "  - {algo: ppo, backbones: [direct-rgb], seeds: [0], init_from: 'bc [final]'}\n",
     "runs[1].init_from = 'bc [final]': those runs are flown last"),
])
def test_fly_last_is_refused_where_no_last_checkpoint_is_meant(tmp_path, capsys, text,
                                                               said) -> None:
    path = tmp_path / "suite.yaml"
    path.write_text(text)
    assert main(["suite", str(path), "--dry-run", "--work", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert said in err and str(path) in err and len(err.strip().splitlines()) == 1, err


def test_one_run_flown_both_ways_is_one_unit_and_two_policies(tmp_path) -> None:
    """Two entries of one recipe, one flown last: one training unit, two flights with their
    own rows' recipe identities; the same entry without ``fly`` keeps its folder."""
    path = bc_suite(tmp_path / "s", ["", ", fly: last, tag: final"])
    plan = resolve(load_suite(path), tmp_path / "w")
    (unit,) = plan.runs
    best, last = plan.flown
    assert best.folder == last.folder == unit.folder and best.weights == unit.folder
    assert last.weights == unit.folder / "checkpoints" / "last" / "pretrained_model"
    assert (best.tag, last.tag) == ("", "final") and best.recipe != last.recipe
    alone = resolve(load_suite(bc_suite(tmp_path / "t", [""])), tmp_path / "w")
    assert alone.runs[0].folder == unit.folder and alone.flown[0].recipe == best.recipe


def _fly_one_way(checkpoint: Path, action: int) -> None:
    """Make a BC checkpoint choose ``action`` everywhere (its head's last layer a constant), so
    that it cannot fly as the run's other policy does."""
    import torch
    from safetensors.torch import load_file, save_file

    path = checkpoint / "model.safetensors"
    weights = load_file(str(path))
    weights["head.2.weight"] = torch.zeros_like(weights["head.2.weight"])
    weights["head.2.bias"] = torch.full_like(weights["head.2.bias"], -10.0)
    weights["head.2.bias"][action] = 10.0
    save_file(weights, str(path), metadata={"format": "pt"})


@pytest.mark.expensive  # records demos, trains and flies
def test_the_suite_flies_the_last_checkpoint_where_an_entry_says_so(tmp_path) -> None:
    """A suite flies a BC run best; its last checkpoint is made to turn hard left; an entry
    flying it last is added. Only the new policy's episodes are flown, under their own id and
    row, and they are the checkpoint's flown directly, not the run's; ``rlnav eval`` keys the
    checkpoint by its run, tagged ``last``."""
    from rlnav.eval.closed_loop import EvalSpec, evaluate_episodes
    from rlnav.eval.run import resolve as resolve_target
    from rlnav.suite.store import EpisodeStore

    first = bc_suite(tmp_path / "s", [""])
    assert run_suite(resolve(load_suite(first), tmp_path / "w"), first.parent, workers=1,
                     console=QUIET)["episodes_flown"] == 3
    path = bc_suite(tmp_path / "s", ["", ", fly: last, tag: final"])
    plan = resolve(load_suite(path), tmp_path / "w")
    run = plan.runs[0].folder
    last = run / "checkpoints" / "last" / "pretrained_model"
    _fly_one_way(last, 0)
    summary = run_suite(plan, path.parent, workers=1, console=QUIET)
    assert (summary["episodes_flown"], summary["episodes_stored"]) == (3, 3)
    plan_record = json.loads((path.parent / "plan.json").read_text())
    policies = plan_record["policies"]
    assert [p["label"] for p in policies] == ["bc direct-rgb", "bc direct-rgb [final]"]
    assert [p["target"] for p in policies] == [str(run)] * 2
    assert [p["weights"] for p in policies] == [str(run), str(last)]
    store = EpisodeStore(path.parent / "episodes")
    spec = EvalSpec("corridor", "route", "test", 3, 0)
    flown = []
    for p, target in zip(policies, (run, last), strict=True):
        key, policy = resolve_target(str(target))
        direct = evaluate_episodes(policy, key, spec, [0, 1, 2])
        stored = store.records([(p["policy_id"], sid, 3) for sid in plan_record["specs"].values()])
        assert [e.trajectory for e in stored] == [e.trajectory for e in direct]
        flown.append([e.trajectory for e in stored])
    assert flown[0] != flown[1]
    key, _ = resolve_target(str(last))
    run_key, _ = resolve_target(str(run))
    assert key.label == "bc direct-rgb [last]" and (key.seed, key.recipe) == (0, run_key.recipe)
    rows = json.loads((path.parent / "leaderboard.json").read_text())["rows"]
    assert {r["policy"] for r in rows} == {"bc direct-rgb", "bc direct-rgb [final]"}
