"""Algorithms come from one registry: a toy A2C (tests/toy_algos/a2c) is added as a user adds
one, and the CLI, the run schema, load_policy and the tables know it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from rlnav.algos import registry
from rlnav.cli import main
from rlnav.runs import RunError, load_policy, read_record
from rlnav.sim.env import NavEnv

REPO = Path(__file__).resolve().parent.parent
TOY = "tests.toy_algos.a2c"


@pytest.fixture
def a2c_registered(monkeypatch):
    monkeypatch.setitem(registry._ADDED, "a2c", TOY)  # the one line a user adds


@pytest.fixture(scope="module")
def a2c_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("a2c") / "run"
    registry.register_algo("a2c", TOY)
    try:
        code = main(["train", "--algo", "a2c", "--backbone", "direct-rgb", "--out", str(run)])
    finally:
        registry._ADDED.pop("a2c", None)
    assert code == 0
    return run


def test_a_registered_algo_trains_evaluates_and_loads_like_a_built_in_one(
    a2c_run, a2c_registered, tmp_path
) -> None:
    record = read_record(a2c_run)
    assert record["algo"] == "a2c" and record["backbone"] == "direct-rgb"
    policy = load_policy(a2c_run)
    saved = load_file(str(a2c_run / "model.safetensors"))
    loaded = policy.policy.state_dict()  # type: ignore[attr-defined]
    assert saved.keys() == {f"policy.{k}" for k in loaded}
    assert all(torch.equal(saved[f"policy.{k}"], v) for k, v in loaded.items())
    # the loaded policy acts as its network's argmax on env observations, the same twice
    env = NavEnv(**record["env"])
    obs, info = env.reset(seed=3)
    again = load_policy(a2c_run)
    actions = []
    for _ in range(4):
        a = policy.act(obs, info)
        assert a == again.act(obs, info)
        actions.append(a)
        obs, *_, info = env.step(a)
    env.close()
    out = tmp_path / "ev"
    args = ["eval", str(a2c_run), "straight", "--family", "corridor", "--episodes", "2"]
    assert main([*args, "--out", str(out), "--fast"]) == 0
    rows = json.loads((out / "summary.json").read_text())["summary"]
    assert sorted(r["policy"].split()[0] for r in rows) == ["a2c", "straight"]
    episodes = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert sum(e["policy"].startswith("a2c") for e in episodes) == 2


def test_train_lists_the_registered_algos(a2c_registered, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    assert "{supervised,ppo,bc,a2c}" in capsys.readouterr().out


def test_a_run_of_an_algo_nobody_registered_is_refused_in_one_line(a2c_run, capsys) -> None:
    assert "a2c" not in registry.known_algos()
    with pytest.raises(RunError, match=r"key 'algo' = 'a2c' is not known; expected one of "
                       r"supervised, ppo, bc"):
        read_record(a2c_run)
    assert main(["eval", str(a2c_run), "--family", "corridor", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "config.json: key 'algo' = 'a2c' is not known" in err and "Traceback" not in err


def test_a_package_without_the_plugin_functions_is_refused(monkeypatch) -> None:
    monkeypatch.setitem(registry._ADDED, "half", "tests.toy_algos")  # a package, no functions
    with pytest.raises(registry.AlgoError, match=r"algo 'half' \(tests.toy_algos\) lacks "
                       r"load_config, config_class, default_out, train_run, load_run, row_algo"):
        registry.get_algo("half")
    with pytest.raises(ValueError, match="lower-case"):
        registry.register_algo("A2C", TOY)


def test_an_entry_point_registers_an_algo_for_every_process(tmp_path) -> None:
    dist = tmp_path / "toy_a2c-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-a2c\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[rlnav.algos]\na2c = {TOY}\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO)])}
    code = (
        "from rlnav.algos.registry import get_algo, known_algos; "
        "print(known_algos(), get_algo('a2c').row_algo({}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "('supervised', 'ppo', 'bc', 'a2c') a2c"


def test_the_built_in_algos_keep_their_row_labels() -> None:
    recipe = {"goal": True, "dagger_rounds": 2}
    labels = {n: registry.get_algo(n).row_algo({"recipe": recipe}) for n in registry.BUILT_IN}
    assert labels == {"supervised": "supervised+goal", "ppo": "ppo", "bc": "bc+dagger"}
    plain = {n: registry.get_algo(n).row_algo({"recipe": {}}) for n in ("supervised", "bc")}
    assert plain == {"supervised": "supervised", "bc": "bc"}
