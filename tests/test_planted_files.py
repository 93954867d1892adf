"""Planted files: pickles that would run code, YAML tags that would build objects, truncated
weights. rlnav refuses each in one line and never runs what they carry."""

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from rlnav.cli import main
from rlnav.data.format import shard_name
from tests.reliability import tally

QUIET = Console(quiet=True)


class Payload:
    """Unpickling this creates ``marker``: the sign that a planted pickle ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _refused(case: str, args: list[str], capsys, marker: Path) -> str:
    tally("files", case, "tried")
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rlnav: error:"), err
    assert not marker.exists(), "the planted pickle ran"
    tally("files", case, "refused")
    return err[0]


@pytest.fixture
def data(direct_rgb_run) -> Path:
    """The shared tiny corridor datasets (train and val at 32x40; tests/conftest.py)."""
    return direct_rgb_run.parent


def _train_args(data, out) -> list[str]:
    sets = {"train_data": data / "train", "val_data": data / "val", "epochs": 2}
    sets |= {"batch_size": 8, "features_dim": 8, "threads": 1}
    flat = [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]
    return ["train", "--algo", "supervised", "--backbone", "direct-rgb", "--out", str(out), *flat]


def test_a_pickle_planted_as_a_training_checkpoint_never_runs(data, tmp_path, capsys) -> None:
    out, marker = tmp_path / "run", tmp_path / "ran"
    assert main(_train_args(data, out)) == 0
    record = json.loads((out / "config.json").read_text())
    record["finished"] = False  # a run to resume, whose checkpoint is the planted pickle
    (out / "config.json").write_text(json.dumps(record))
    (out / "checkpoint.pt").write_bytes(pickle.dumps(Payload(marker)))
    err = _refused(
        "a pickle as a training checkpoint (train --resume)",
        [*_train_args(data, out), "--resume"],
        capsys,
        marker,
    )
    assert "checkpoint.pt" in err


def test_a_pickle_or_a_truncation_planted_as_weights_is_refused(data, tmp_path, capsys) -> None:
    out, marker = tmp_path / "run", tmp_path / "ran"
    assert main(_train_args(data, out)) == 0
    weights = out / "model.safetensors"
    good = weights.read_bytes()
    eval_args = ["eval-offline", str(out), "--data", str(data / "val"), "--split", "val"]
    for case, content in (
        ("a pickle as model.safetensors", pickle.dumps(Payload(marker))),
        ("a truncated model.safetensors", good[: len(good) // 2]),
    ):
        weights.write_bytes(content)
        assert "model.safetensors" in _refused(case, eval_args, capsys, marker)


def test_a_pickled_array_planted_in_a_dataset_never_runs(data, tmp_path, capsys) -> None:
    ds, marker = Path(shutil.copytree(data / "val", tmp_path / "val")), tmp_path / "ran"
    np.save(
        ds / shard_name(0) / "label.npy",
        np.array([Payload(marker)] * 8, dtype=object),
        allow_pickle=True,
    )
    err = _refused(
        "a pickled object array in a dataset shard", ["data", "stats", str(ds)], capsys, marker
    )
    assert "label.npy" in err


@pytest.mark.parametrize(
    "tag", ["!!python/object/apply:builtins.open", "!!python/name:os.system", "!!binary aGk="]
)
def test_a_yaml_tag_in_a_recipe_builds_nothing(data, tmp_path, capsys, tag) -> None:
    marker = tmp_path / "ran"
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text(f"lr: {tag} [{str(marker)!r}, 'w']\n")  # a key --set leaves to the recipe
    err = _refused(
        "YAML tags in a recipe (python objects, binary)",
        [*_train_args(data, tmp_path / "run"), "--recipe", str(recipe)],
        capsys,
        marker,
    )
    assert "recipe.yaml" in err
