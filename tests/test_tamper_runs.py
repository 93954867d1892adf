"""The generic tamperer (tests/tamper.py) on every file of a run folder and a demo dataset
(issue 23): a supervised, a PPO and a BC run's config.json, weights and resumable state, BC's
LeRobot config and processor files, and the demos' spec, info.json and parquet columns. Each
reader refuses in one line naming the file, or gives the pristine file's result."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from rlnav.data.format import DatasetError
from rlnav.runs import load_policy
from rlnav.sim.env import NavEnv
from tests.reliability import tally
from tests.tamper import (
    TENSOR_MUTATIONS,
    Command,
    Verdict,
    json_file_cases,
    kind_of,
    report,
    run_command,
    torch_saved,
)

pytestmark = pytest.mark.expensive
QUIET = Console(quiet=True)
SIZE = (32, 40)


@pytest.fixture(scope="module")
def observations() -> list[dict[str, Any]]:
    """Four corridor observations at 32x40 with every image key and the goal."""
    env = NavEnv(family="corridor", split="val", size=SIZE, obs_keys=["rgb"], goal=True)
    obs, _ = env.reset(seed=4)
    out = [obs]
    for a in (2, 1, 3):
        obs, *_ = env.step(a)
        out.append(obs)
    env.close()
    return out


def _acts(run: Path, observations: list[dict[str, Any]]) -> list[int]:
    policy = load_policy(run)
    policy.reset(0)
    return [policy.act(obs, {}) for obs in observations]


def _tamper(
    verdict: Verdict,
    pristine_run: Path,
    tmp_path: Path,
    rel: str,
    cases: Any,
    read: Callable[[Path], Any],
    commands: Sequence[Command] = (),
    capsys: Any = None,
    prepare: Callable[[Path], None] = lambda copy: None,
) -> None:
    """Each (name, bytes) of ``cases`` written to ``rel`` in a fresh copy of the run (made
    ready by ``prepare``), then ``read`` of the copy judged against ``read`` of the pristine
    run; on the first refused case of each catalogue mutation, ``commands`` run too."""

    def fresh() -> Path:
        copy = tmp_path / "t" / pristine_run.name
        shutil.rmtree(copy.parent, ignore_errors=True)
        shutil.copytree(pristine_run, copy, symlinks=True, ignore=shutil.ignore_patterns("tb"))
        prepare(copy)
        return copy

    expected = read(pristine_run)
    pristine_out = {}
    for command in commands:
        if command.may_accept:  # what it prints for the untampered folder, at the same path
            copy = fresh()
            code, out, err = run_command(command.argv(copy, copy.parent / "out"), capsys)
            assert code == 0, err
            pristine_out[command.name] = out
    tried: set[str] = set()
    for name, data in cases:
        copy = fresh()
        (copy / rel).write_bytes(data)
        case = f"{rel}: {name}"
        verdict.judge(case, copy, lambda c=copy: read(c), expected)
        if case in verdict.messages and kind_of(name) not in tried:
            tried.add(kind_of(name))
            verdict.commands(case, copy, commands, capsys, pristine_out)


def _tensor_cases(path: Path) -> list[tuple[str, bytes]]:
    raw = path.read_bytes()
    return [(name, fn(raw)) for name, fn in TENSOR_MUTATIONS.items()]


def _eval(folder: Path, out: Path) -> list[str]:
    return ["eval", str(folder), "--family", "corridor", "--episodes", "1", "--out", str(out)]


EVAL = Command("eval", _eval, exact=True)


def _resume(run: Path, may_accept: bool) -> Command:
    """``rlnav train --resume`` of a run in its folder, with every setting of ``run``'s recipe
    (so that only the tampered file can make it refuse). ``may_accept``: the run is finished,
    and --resume reads its config.json only to say so (or to refuse other settings, in its own
    words); otherwise it must refuse with the reader's message."""
    import json

    record = json.loads((run / "config.json").read_text())
    sets = [a for k, v in record["recipe"].items() for a in ("--set", f"{k}={json.dumps(v)}")]

    def argv(folder: Path, out: Path) -> list[str]:
        return ["train", "--algo", record["algo"], "--backbone", record["backbone"],
                "--seed", str(record["seed"]), "--out", str(folder), "--resume", *sets]

    return Command("train --resume", argv, exact=not may_accept, may_accept=may_accept)


def _unfinished(copy: Path) -> None:
    """A run folder as a kill before its end leaves it: config.json not finished."""
    import json

    record = json.loads((copy / "config.json").read_text())
    (copy / "config.json").write_text(json.dumps({**record, "finished": False}))


def test_supervised_run_files_tampered(direct_rgb_run, tmp_path, observations, capsys) -> None:
    import json

    verdict = Verdict()
    acts = lambda run: _acts(run, observations)  # noqa: E731
    val = json.loads((direct_rgb_run / "config.json").read_text())["recipe"]["val_data"]
    offline = Command("eval-offline", lambda f, o: [
        "eval-offline", str(f), "--data", val, "--split", "val", "--out", str(o)
    ], may_accept=True)  # its own loader (load_classifier): refused, or the pristine table
    _tamper(verdict, direct_rgb_run, tmp_path, "config.json",
            json_file_cases(direct_rgb_run / "config.json", 2), acts,
            [EVAL, offline, _resume(direct_rgb_run, may_accept=True)], capsys)
    _tamper(verdict, direct_rgb_run, tmp_path, "model.safetensors",
            _tensor_cases(direct_rgb_run / "model.safetensors"), acts, [EVAL, offline], capsys)
    report(verdict, "a supervised run's config.json or weights (the tamperer's catalogue)")



@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory) -> Path:
    """A tiny finished PPO direct-RGB run at 32x40 with a resumable ``last/``."""
    from rlnav.algos.ppo.config import load_config
    from rlnav.algos.ppo.train import train_ppo

    cfg = load_config(overrides={
        "n_envs": 2, "vec_env": "dummy", "n_steps": 16, "batch_size": 16, "n_epochs": 1,
        "total_timesteps": 32, "eval_freq": 16, "eval_episodes": 1, "features_dim": 8,
        "image_size": list(SIZE), "max_steps": 8, "reproducible": False,
    })
    return train_ppo("direct-rgb", 0, tmp_path_factory.mktemp("ppo") / "run", cfg, console=QUIET)


def test_ppo_run_files_tampered(ppo_run, tmp_path, observations, capsys) -> None:
    from rlnav.algos.ppo.train import _read_last_state

    verdict = Verdict()
    acts = lambda run: _acts(run, observations)  # noqa: E731
    _tamper(verdict, ppo_run, tmp_path, "config.json",
            json_file_cases(ppo_run / "config.json", 3), acts,
            [EVAL, _resume(ppo_run, may_accept=True)], capsys)
    _tamper(verdict, ppo_run, tmp_path, "model.safetensors",
            _tensor_cases(ppo_run / "model.safetensors"), acts, [EVAL], capsys)
    _tamper(verdict, ppo_run, tmp_path, "last/state.json",
            json_file_cases(ppo_run / "last" / "state.json", 3, vary_numbers=False),
            lambda run: _read_last_state(run / "last" / "state.json"),
            [_resume(ppo_run, may_accept=False)], capsys, prepare=_unfinished)
    report(verdict, "a PPO run's config.json, weights or last/state.json (the catalogue)")


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    """Two expert episodes in corridor worlds at 32x40."""
    from rlnav.demos.record import DemoSpec, record_demos

    out = tmp_path_factory.mktemp("demos") / "corridor"
    return record_demos(DemoSpec("corridor", episodes=2, seed=3, size=SIZE), out, console=QUIET)


@pytest.fixture(scope="module")
def bc_run(demos, tmp_path_factory) -> Path:
    """A tiny BC run through ``rlnav train --algo bc``."""
    from rlnav.cli import main

    out = tmp_path_factory.mktemp("bc") / "run"
    args = ["train", "--algo", "bc", "--backbone", "direct-rgb", "--out", str(out),
            "--set", f"dataset={demos}"]
    for kv in ("steps=2", "eval_freq=1", "eval_episodes=1", "features_dim=8", "head_hidden=8",
               "batch_size=4", "reproducible=false"):
        args += ["--set", kv]
    assert main(args) == 0
    return out


def test_bc_run_files_tampered(bc_run, tmp_path, observations, capsys) -> None:
    from rlnav.algos.bc.train import _read_bc_state

    verdict = Verdict()
    acts = lambda run: _acts(run, observations)  # noqa: E731
    for rel, depth in (("config.json", 2), ("pretrained_model/config.json", 3),
                       ("pretrained_model/policy_preprocessor.json", 6),
                       ("pretrained_model/policy_postprocessor.json", 6)):
        commands = [EVAL, _resume(bc_run, may_accept=True)] if rel == "config.json" else [EVAL]
        _tamper(verdict, bc_run, tmp_path, rel, json_file_cases(bc_run / rel, depth), acts,
                commands, capsys)
    _tamper(verdict, bc_run, tmp_path, "pretrained_model/model.safetensors",
            _tensor_cases(bc_run / "pretrained_model" / "model.safetensors"), acts, [EVAL],
            capsys)
    state = "checkpoints/last/rlnav_state.json"
    _tamper(verdict, bc_run, tmp_path, state,
            json_file_cases(bc_run / state, 3, vary_numbers=False),
            lambda run: _read_bc_state(run / state),
            [_resume(bc_run, may_accept=False)], capsys, prepare=_unfinished)
    report(verdict, "a BC run's config, LeRobot config, processors, weights or state (catalogue)")


def _train_bc(folder: Path, out: Path) -> list[str]:
    return ["train", "--algo", "bc", "--backbone", "direct-rgb", "--out", str(out),
            "--set", f"dataset={folder}", "--set", "steps=1"]


TRAIN_BC = Command("train --algo bc", _train_bc, exact=True)
# a rerun of the recording: it reads the spec only, to say the demos are recorded already
RECORD = Command("data demos", lambda folder, out: [
    "data", "demos", "--family", "corridor", "--episodes", "2", "--seed", "3", "--size", "32x40",
    "--out", str(folder)], may_accept=True)


def test_demo_files_tampered(demos, tmp_path, capsys) -> None:
    from rlnav.demos.schema import check_demos

    verdict = Verdict()
    for rel, depth, vary in (("meta/rlnav_demos.json", 2, False), ("meta/info.json", 3, True)):
        cases = json_file_cases(demos / rel, depth, vary_numbers=vary)
        commands = [TRAIN_BC, RECORD] if rel == "meta/rlnav_demos.json" else [TRAIN_BC]
        _tamper(verdict, demos, tmp_path, rel, cases, check_demos, commands, capsys)
    report(verdict, "a demo dataset's spec or info.json (the tamperer's catalogue)")


def _png(h: int, w: int) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (w, h)).save(buf, "PNG")
    return buf.getvalue()


def _column(name: str, fn: Callable[[list], list]) -> Callable[[Any], Any]:
    import pyarrow as pa

    def go(table: Any) -> Any:
        i = table.schema.get_field_index(name)
        field = table.schema.field(name)
        return table.set_column(i, field, pa.array(fn(table.column(name).to_pylist()), field.type))

    return go


PARQUET_MUTATIONS: dict[str, Callable[[Any], Any]] = {
    "action 7": _column("action", lambda c: [7] * len(c)),
    "action -1": _column("action", lambda c: [-1] * len(c)),
    "flown_action 5": _column("flown_action", lambda c: [5] * len(c)),
    "goal NaN": _column("observation.goal", lambda c: [[float("nan"), 0.0]] * len(c)),
    "pose inf": _column("pose", lambda c: [[float("inf"), 0.0, 0.0]] * len(c)),
    "image not a PNG": _column("observation.images.rgb",
                               lambda c: [{"bytes": b"not a png", "path": None}] * len(c)),
    "image of another size": _column("observation.images.rgb",
                                     lambda c: [{"bytes": _png(64, 80), "path": None}] * len(c)),
    "image a 10,000 px square bomb": _column(
        "observation.images.rgb", lambda c: [{"bytes": _png(10_000, 10_000), "path": None}] * len(c)
    ),
    "image read from a path": _column("observation.images.rgb",
                                      lambda c: [{"bytes": None, "path": "/etc/passwd"}] * len(c)),
    "frame_index negative": _column("frame_index", lambda c: [-1] * len(c)),
    "action column dropped": lambda t: t.drop(["action"]),
}


def test_demo_parquet_rows_tampered(demos, tmp_path, capsys) -> None:
    """Each was a traceback (IndexError in the loss, PIL's UnidentifiedImageError, a torch
    shape error), NaN trained silently, or (the bomb) the machine ran out of memory decoding
    85 frames of 300 MB: now one line naming the parquet file, before LeRobot decodes any,
    through ``rlnav train --algo bc``."""
    import resource

    import pyarrow.parquet as pq

    from rlnav.cli import main

    for mutation, fn in PARQUET_MUTATIONS.items():
        root = Path(shutil.copytree(demos, tmp_path / mutation))
        path = next((root / "data").rglob("*.parquet"))
        pq.write_table(fn(pq.read_table(path)), path)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        tally("files", "a demo dataset's parquet rows tampered", "tried")
        out = tmp_path / f"run-{mutation}"
        code = main(["train", "--algo", "bc", "--backbone", "direct-rgb", "--out", str(out),
                     "--set", f"dataset={root}", "--set", "steps=1"])
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert str(path) in err and not (out / "config.json").exists(), mutation
        assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000, mutation
        tally("files", "a demo dataset's parquet rows tampered", "refused")


def _frames(root: Path) -> dict[str, Any]:
    """What BC trains on: every frame's uint8 RGB, goal, action and episode start, through
    ``open_demos`` (which checks the dataset first) and LeRobot."""
    from rlnav.algos.bc.train import FrameCache

    cache = FrameCache(root, ("rgb",))
    return {k: v.numpy().tolist() for k, v in cache.data.items()}


def test_demo_parquet_columns_tampered(demos, tmp_path, capsys) -> None:
    """Every column of the demos' parquet file dropped, null, text, out of range or (the
    bookkeeping ones) reversed: refused in one line, or BC reads the same frames."""
    from tests.tamper import parquet_cases

    rel = str(next((demos / "data").rglob("*.parquet")).relative_to(demos))
    verdict = Verdict()
    _tamper(verdict, demos, tmp_path, rel, parquet_cases(demos / rel), _frames, [TRAIN_BC],
            capsys)
    report(verdict, "a demo dataset's parquet columns (the tamperer's catalogue)")


def _total(params: Any) -> float:
    """The sum of every weight, in double precision (a checksum of what was loaded)."""
    return float(sum(p.detach().double().sum() for p in params))


def _resumer(bc_run: Path) -> Callable[[Path], Any]:
    """What a BC ``--resume`` restores from a run folder (its step, optimizer, scheduler,
    weights and history), through one trainer built once and resumed from each copy."""
    import json

    import torch

    from rlnav.algos.bc.config import BCConfig
    from rlnav.algos.bc.train import BCTrainer

    recipe = json.loads((bc_run / "config.json").read_text())["recipe"]
    trainer = BCTrainer("direct-rgb", 0, bc_run, BCConfig(**recipe), QUIET)
    trainer.build()

    def resumed(run: Path) -> Any:
        trainer.out = run
        trainer.resume()
        opt = trainer.optimizer.state_dict()
        return {
            "step": trainer.step,
            "groups": json.dumps(opt["param_groups"], default=str),
            "scheduler": json.dumps(trainer.scheduler.state_dict(), default=str),
            "state": sorted((k, n, float(t.sum())) for k, v in opt["state"].items()
                            for n, t in v.items()),
            "weights": _total(trainer.policy.parameters()),
            "rng": int(torch.get_rng_state().sum()),
            "history": trainer.history,
        }

    return resumed


def test_bc_checkpoint_training_state_tampered(bc_run, tmp_path, capsys) -> None:
    """LeRobot's training_state/ loaded anything: "betas": "x" failed at the next step (a
    traceback mid-training), state tensors of another shape were taken."""
    resumed = _resumer(bc_run)
    resume = [_resume(bc_run, may_accept=False)]
    verdict = Verdict()
    state = Path("checkpoints/last/training_state")
    for name in ("training_step.json", "optimizer_param_groups.json", "scheduler_state.json"):
        cases = json_file_cases(bc_run / state / name, 3, vary_numbers=False)
        _tamper(verdict, bc_run, tmp_path, str(state / name), cases, resumed, resume, capsys,
                _unfinished)
    for name in ("optimizer_state.safetensors", "rng_state.safetensors"):
        cases = _tensor_cases(bc_run / state / name)
        _tamper(verdict, bc_run, tmp_path, str(state / name), cases, resumed, resume, capsys,
                _unfinished)
    weights = "checkpoints/last/pretrained_model/model.safetensors"
    _tamper(verdict, bc_run, tmp_path, weights, _tensor_cases(bc_run / weights), resumed,
            resume, capsys, _unfinished)
    report(verdict, "a BC checkpoint's training_state or weights at --resume (catalogue)")


def _ppo_resumer(ppo_run: Path) -> Callable[[Path], Any]:
    """What a PPO ``--resume`` restores from a run folder's ``last/`` (weights, optimizer,
    timesteps, generators), through one trainer built once and resumed from each copy."""
    import json
    import random

    import numpy as np
    import torch

    from rlnav.algos.ppo.config import PPOConfig
    from rlnav.algos.ppo.train import PPOTrainer, _read_last_state

    recipe = json.loads((ppo_run / "config.json").read_text())["recipe"]
    trainer = PPOTrainer("direct-rgb", 0, ppo_run, PPOConfig(**recipe), QUIET)
    trainer.build()

    def resumed(run: Path) -> Any:
        trainer.out = run
        done = trainer.resume(_read_last_state(run / "last" / "state.json"))
        opt = trainer.model.policy.optimizer.state_dict()
        return {
            "done": done,
            "weights": _total(trainer.model.policy.parameters()),
            "groups": json.dumps(opt["param_groups"], default=str),
            "state": sorted((k, n, float(t.sum())) for k, v in opt["state"].items()
                            for n, t in v.items()),
            "rng": (int(torch.get_rng_state().sum()), float(np.random.random()),  # noqa: NPY002
                    random.random()),
            "updates": trainer.model._n_updates,
            "episodes": (list(trainer.model.ep_info_buffer), list(trainer.model.ep_success_buffer)),
            "layout": {k: v.strides for k, v in trainer.model._last_obs.items()},
        }

    return resumed


def test_ppo_last_checkpoint_tampered(ppo_run, tmp_path, capsys) -> None:
    """A PPO checkpoint's weights of another shape, an optimizer state that torch takes and
    fails on at the next step, a truncated rollout tensor file: tracebacks before."""
    import json

    resumed = _ppo_resumer(ppo_run)
    resume = [_resume(ppo_run, may_accept=False)]
    verdict = Verdict()
    name = json.loads((ppo_run / "last" / "state.json").read_text())["checkpoint"]
    folder = Path("last") / name
    for file in ("weights.safetensors", "rollout.safetensors"):
        cases = _tensor_cases(ppo_run / folder / file)
        _tamper(verdict, ppo_run, tmp_path, str(folder / file), cases, resumed, resume, capsys,
                _unfinished)
    cases = json_file_cases(ppo_run / folder / "rollout.json", 3, vary_numbers=False)
    _tamper(verdict, ppo_run, tmp_path, str(folder / "rollout.json"), cases, resumed, resume,
            capsys, _unfinished)
    raw = (ppo_run / folder / "optimizer.pt").read_bytes()
    cases = [("truncated", raw[: len(raw) // 2]), ("empty", b""), ("a pickle", b"\x80\x04K\x01.")]
    cases += _optimizer_cases(ppo_run / folder / "optimizer.pt")
    _tamper(verdict, ppo_run, tmp_path, str(folder / "optimizer.pt"), cases, resumed, resume,
            capsys, _unfinished)
    report(verdict, "a PPO checkpoint's weights, optimizer or rollout state at --resume")


def _optimizer_cases(path: Path) -> list[tuple[str, bytes]]:
    """optimizer.pt rewritten by torch with one change each: a param-group value of another
    type, a parameter more, a state tensor of another shape, NaN in a state tensor."""
    import torch

    def saved(edit: Callable[[dict], None]) -> bytes:
        return torch_saved(path, edit)

    first = lambda s: next(iter(s["state"].values()))  # noqa: E731
    return [
        ("betas a string", saved(lambda s: s["param_groups"][0].update(betas="x"))),
        ("lr negative", saved(lambda s: s["param_groups"][0].update(lr=-1.0))),
        ("a parameter more", saved(lambda s: s["param_groups"][0]["params"].append(999))),
        ("a group key deleted", saved(lambda s: s["param_groups"][0].pop("eps"))),
        ("exp_avg of another shape",
         saved(lambda s: first(s).update(exp_avg=torch.zeros(3, 3)))),
        ("exp_avg_sq NaN", saved(lambda s: first(s)["exp_avg_sq"].fill_(float("nan")))),
        ("state of a parameter it lacks", saved(lambda s: s["state"].update({999: first(s)}))),
    ]


def test_demos_in_a_family_file_read_their_own_copy_of_it(tmp_path, capsys) -> None:
    """A demo spec naming a family file made BC read that file wherever it pointed (a file
    outside the dataset read because one inside names it): the recording keeps a copy in
    meta/, and only the copy is read."""
    from rlnav.cli import main
    from rlnav.demos.record import DemoSpec, record_demos
    from rlnav.demos.schema import FAMILY_FILE, check_demos
    from rlnav.world.config import envs_dir

    mine = tmp_path / "my-corridor.yaml"
    shutil.copyfile(envs_dir() / "corridor.yaml", mine)
    spec = DemoSpec(str(mine), episodes=1, seed=1, size=SIZE)
    out = record_demos(spec, tmp_path / "demos", console=QUIET)
    copy = out / "meta" / FAMILY_FILE
    assert copy.read_bytes() == mine.read_bytes()
    mine.unlink()  # the file the spec names is gone: the dataset still trains
    assert check_demos(out).family == str(copy)
    args = ["train", "--algo", "bc", "--backbone", "direct-rgb", "--out", str(tmp_path / "run"),
            "--set", f"dataset={out}"]
    for kv in ("steps=1", "eval_freq=0", "eval_episodes=1", "features_dim=8", "head_hidden=8",
               "batch_size=4", "reproducible=false"):
        args += ["--set", kv]
    assert main(args) == 0, capsys.readouterr().err
    tally("files", "a demo spec naming a family file elsewhere", "tried", 2)
    copy.unlink()
    copy.symlink_to(envs_dir() / "corridor.yaml")  # a link out of the dataset, then none
    for remove in (copy.unlink, lambda: None):
        with pytest.raises(DatasetError, match=r"names a family file, and the dataset holds no"):
            check_demos(out)
        remove()
    tally("files", "a demo spec naming a family file elsewhere", "refused", 2)


def test_an_interrupted_recordings_own_files_tampered(demos, tmp_path, capsys) -> None:
    """A rerun of ``rlnav data demos`` reads what the interrupted one left beside --out: the
    spec it was recording (a traceback on a file not UTF-8 or nested deep) and each finished
    chunk's marker (a KeyError without "frames"). Every catalogue mutation: one line, exit 2."""
    from rlnav.demos.record import SPEC_FILE

    out = tmp_path / "demos"
    staging = tmp_path / "demos.partial"
    spec = demos / "meta" / SPEC_FILE
    marker = tmp_path / "marker.json"
    marker.write_text('{"frames": 12}')
    cases = [(staging / SPEC_FILE, c) for c in json_file_cases(spec, 2, vary_numbers=False)]
    cases += [(staging / "chunk-000.done", c) for c in json_file_cases(marker, 1, False)]
    for path, (name, data) in cases:
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        shutil.copyfile(spec, staging / SPEC_FILE)
        path.write_bytes(data)
        tally("files", "an interrupted recording's spec or chunk marker (catalogue)", "tried")
        code, _, err = run_command(RECORD.argv(out, out), capsys)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and "Traceback" not in err, (name, err)
        assert str(path) in lines[0] and not out.exists(), (name, lines[0])
        for outcome in ("refused", "commands"):  # the reader is the command, rlnav data demos
            tally("files", "an interrupted recording's spec or chunk marker (catalogue)", outcome)


def _cli(argv: Callable[[Path, Path], list[str]], capsys: Any, output: str) -> Callable:
    """A command as a reader for :class:`Verdict`: the bytes of the ``output`` file it writes,
    or its one-line refusal raised as a RunError (anything else fails the case)."""
    from rlnav.runs import RunError

    def read(folder: Path) -> bytes:
        out = folder.parent / output
        code, _, err = run_command(argv(folder, out), capsys)
        lines = err.strip().splitlines()
        if code == 2 and len(lines) == 1 and "Traceback" not in err and not out.exists():
            raise RunError(lines[0])
        assert code == 0, f"exit {code}: {err[-300:]}"
        return out.read_bytes()

    return read


def _first_row(fn: Callable[[list[bytes]], list[bytes]]) -> Callable[[bytes], bytes]:
    """A mutation of the first data row's cells."""

    def go(raw: bytes) -> bytes:
        lines = raw.split(b"\n")
        lines[1] = b",".join(fn(lines[1].split(b",")))
        return b"\n".join(lines)

    return go


CSV_MUTATIONS: dict[str, Callable[[bytes], bytes]] = {
    "truncated mid-row": lambda b: b[: len(b) - 7],
    "empty": lambda b: b"",
    "UTF-16": lambda b: b.decode().encode("utf-16"),
    "header only": lambda b: b.split(b"\n")[0] + b"\n",
    "a column dropped from the header": lambda b: b.replace(b"success,", b"", 1),
    "a cell text": _first_row(lambda cells: [b"x", *cells[1:]]),
    "a cell NaN": _first_row(lambda cells: [b"nan", *cells[1:]]),
    "success NaN everywhere": lambda b: b.replace(b",0.0,", b",nan,"),
    "a header name twice": lambda b: b.replace(b"success", b"route_progress", 1),
    "a row one cell longer": _first_row(lambda cells: [*cells, b"1"]),
}


def test_learning_curves_of_tampered_runs(ppo_run, bc_run, tmp_path, capsys) -> None:
    """``rlnav curves`` read config.json with json.loads (a RecursionError, a KeyError, an
    AttributeError) and evaluations.csv with csv (a KeyError, float('x')): now one line
    naming the file, or the figure of the untampered run."""
    verdict = Verdict()
    curves = _cli(lambda f, o: ["curves", str(f), "--out", str(o)], capsys, "curves.png")
    for run, offset in ((ppo_run, 0), (bc_run, 5)):
        _tamper(verdict, run, tmp_path, "config.json",
                json_file_cases(run / "config.json", 2, offset), curves)
        raw = (run / "evaluations.csv").read_bytes()
        cases = [(name, fn(raw)) for name, fn in CSV_MUTATIONS.items()]
        _tamper(verdict, run, tmp_path, "evaluations.csv", cases, curves)
    verdict.counts["commands"] = verdict.counts["tried"]  # each case is read by the command
    report(verdict, "a run's config.json or evaluations.csv read by rlnav curves (catalogue)")


@pytest.fixture(scope="module")
def interrupted_supervised(direct_rgb_run, tmp_path_factory) -> Path:
    """A supervised direct-RGB run of 2 epochs interrupted after the first: its config.json
    unfinished and the checkpoint.pt that epoch wrote."""
    import json

    import rlnav.algos.supervised.train as supervised
    from rlnav.algos.supervised.config import load_config as load_supervised_config

    recipe = json.loads((direct_rgb_run / "config.json").read_text())["recipe"]
    cfg = load_supervised_config(overrides={**recipe, "epochs": 2})
    out = tmp_path_factory.mktemp("interrupted") / "run"
    real, calls = supervised._epoch, []

    def epoch_then_stop(*args: Any) -> Any:
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    supervised._epoch = epoch_then_stop
    try:
        with pytest.raises(KeyboardInterrupt):
            supervised.train_supervised("direct-rgb", 0, out, cfg, console=QUIET)
    finally:
        supervised._epoch = real
    assert (out / "checkpoint.pt").is_file()
    return out


def _checkpoint_cases(path: Path) -> list[tuple[str, bytes]]:
    """checkpoint.pt rewritten by torch with one change each (every key deleted or given a
    value of the catalogue, history's JSON through the catalogue, tensors reshaped, NaN,
    removed, the optimizer as in :func:`_optimizer_cases`), and the file mutations."""
    import json

    import torch

    from tests.tamper import json_cases

    def saved(edit: Callable[[dict], None]) -> bytes:
        return torch_saved(path, edit)

    raw = path.read_bytes()
    cases = [("truncated", raw[: len(raw) // 2]), ("empty", b""), ("a pickle", b"\x80\x04K\x01.")]
    scalars = {"phase": [1, -1, "0", 0.0, None], "epoch": [1, 5, -1, True], "best_score":
               [float("nan"), "x", None], "history": ["[", "[]", 7, "x" * 10]}
    for key, values in scalars.items():
        cases.append((f"{key} deleted", saved(lambda s, k=key: s.pop(k))))
        cases += [(f"{key} = {v!r}", saved(lambda s, k=key, v=v: s.update({k: v})))
                  for v in values]
    history = json.loads(torch.load(path, weights_only=True)["history"])
    for name, doc in json_cases(history, 3):
        cases.append((f"history: {name}", saved(lambda s, d=doc: s.update(history=json.dumps(d)))))
    for key in ("model", "best_state"):
        first = lambda s, k=key: next(iter(s[k]))  # noqa: E731
        cases += [
            (f"{key}: a tensor reshaped",
             saved(lambda s, k=key, f=first: s[k].update({f(s): s[k][f(s)].reshape(-1)[:1]}))),
            (f"{key}: a tensor NaN",
             saved(lambda s, k=key, f=first: s[k][f(s)].fill_(float("nan")))),
            (f"{key}: a tensor removed", saved(lambda s, k=key, f=first: s[k].pop(f(s)))),
            (f"{key}: a tensor planted", saved(lambda s, k=key: s[k].update(x=torch.zeros(1)))),
            (f"{key}: a list", saved(lambda s, k=key: s.update({k: [1]}))),
        ]
    first = lambda s: next(iter(s["optim"]["state"].values()))  # noqa: E731
    cases += [
        ("optim: betas a string", saved(lambda s: s["optim"]["param_groups"][0].update(betas="x"))),
        ("optim: a parameter more", saved(lambda s: s["optim"]["param_groups"][0]["params"]
                                          .append(999))),
        ("optim: exp_avg of another shape",
         saved(lambda s: first(s).update(exp_avg=torch.ones(2)))),
        ("optim: state deleted", saved(lambda s: s["optim"].pop("state"))),
        ("optim: a list", saved(lambda s: s.update(optim=[]))),
    ]
    return cases


def test_supervised_checkpoint_tampered(interrupted_supervised, tmp_path, capsys) -> None:
    """A supervised --resume loaded checkpoint.pt unchecked: weights of another shape (a
    traceback in load_state_dict), phase 1 of a one-phase run (IndexError), history not JSON
    (JSONDecodeError), an optimizer state failing at the next step. Now each is refused in one
    line naming the file, by the reader and by ``rlnav train --resume``, which keeps it."""
    import json

    import rlnav.algos.supervised.train as supervised
    from rlnav.algos.supervised.model import build_model
    from rlnav.algos.supervised.resume import read_checkpoint

    record = json.loads((interrupted_supervised / "config.json").read_text())
    cfg = supervised.SupervisedConfig(**record["recipe"])
    h, w = record["image_size"]
    model = build_model("direct-rgb", cfg.features_dim, h, w, cfg.goal, cfg.fusion, cfg.frames)
    phases = supervised._phases(model, cfg)

    def resumed(run: Path) -> Any:
        got = read_checkpoint(run / "checkpoint.pt", model, phases,
                              lambda p: supervised._adam(p, cfg))
        return (got.phase, got.next_epoch, got.best["score"], got.history,
                _total(got.model.values()), _total(got.best["state"].values()))

    verdict = Verdict()
    _tamper(verdict, interrupted_supervised, tmp_path, "checkpoint.pt",
            _checkpoint_cases(interrupted_supervised / "checkpoint.pt"), resumed,
            [_resume(interrupted_supervised, may_accept=False)], capsys)
    report(verdict, "a supervised run's checkpoint.pt at --resume (catalogue)")
