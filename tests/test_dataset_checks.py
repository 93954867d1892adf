"""Datasets validate what they read: every shard meta.json promises, finite values, labels in
range; an interrupted collection is finished, never used as it is (issue 11)."""

import shutil

import numpy as np
import pytest
from rich.console import Console

from rlnav.algos.supervised.train import ensure_dataset
from rlnav.cli import main
from rlnav.data.collect import CollectConfig, collect
from rlnav.data.format import DatasetError, FrameDataset, shard_name
from tests.reliability import tally

QUIET = Console(quiet=True)
SMALL = {"height": 16, "width": 20, "frames_per_shard": 8}


@pytest.fixture
def dataset(tmp_path):
    """20 frames in three shards (8, 8, 4)."""
    return collect(
        CollectConfig("corridor", "train", 20, 0, **SMALL), tmp_path / "d", console=QUIET
    )


def _one_line_error(args, capsys) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    return err[0]


def test_a_dataset_missing_a_shard_is_refused_by_every_reader(dataset, capsys) -> None:
    """The outside probe's case: a killed collection trained on 256 of 600 frames, exit 0."""
    shutil.rmtree(dataset / shard_name(2))
    tally("files", "a dataset missing a shard meta.json promises", "tried")
    with pytest.raises(DatasetError, match=r"meta.json: key 'shards' = 3, but the complete"):
        FrameDataset.open(dataset)
    assert "key 'shards' = 3" in _one_line_error(["data", "stats", str(dataset)], capsys)
    tally("files", "a dataset missing a shard meta.json promises", "refused")


def test_a_runs_own_interrupted_collection_is_finished_to_the_same_frames(tmp_path) -> None:
    cfg = CollectConfig("corridor", "train", 300, 0)  # what a run collects: 256 + 44 frames
    killed = collect(cfg, tmp_path / "k", console=QUIET)
    shutil.rmtree(killed / shard_name(1))
    ds = ensure_dataset(killed, "corridor", "train", 300, 0, QUIET)
    whole = FrameDataset.open(collect(cfg, tmp_path / "w", console=QUIET))
    assert len(ds) == 300
    for f in ("rgb", "depth", "label", "costs"):
        assert np.array_equal(ds.field(f), whole.field(f))


def test_an_incomplete_dataset_of_other_settings_is_not_finished_silently(dataset) -> None:
    shutil.rmtree(dataset / shard_name(1))
    with pytest.raises(DatasetError, match="key 'shards'"):
        ensure_dataset(dataset, "corridor", "train", 20, 5, QUIET)  # another seed: not its own


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("depth", np.nan, r"depth.npy: NaN or inf in 1 of 8 frames"),
        ("costs", np.inf, r"costs.npy: NaN or inf"),
        ("label", -1, r"label.npy: labels in \[-1, .*expected \[0, 4\]"),
        ("label", 5, r"label.npy: labels in .*5\]; expected \[0, 4\]"),
    ],
)
def test_non_finite_values_and_labels_out_of_range_are_refused(
    dataset, field, value, match
) -> None:
    path = dataset / shard_name(1) / f"{field}.npy"
    a = np.load(path)
    a[3] = value
    np.save(path, a)
    tally("files", "a dataset with NaN, inf or a label out of range", "tried")
    with pytest.raises(DatasetError, match=match):
        FrameDataset.open(dataset)
    tally("files", "a dataset with NaN, inf or a label out of range", "refused")


def test_a_shard_whose_fields_disagree_in_length_is_refused(dataset) -> None:
    path = dataset / shard_name(0) / "depth.npy"
    np.save(path, np.load(path)[:5])
    tally("files", "a dataset shard whose fields differ in length", "tried")
    with pytest.raises(DatasetError, match=r"depth.npy: 5 frames, label.npy has 8"):
        FrameDataset.open(dataset)
    tally("files", "a dataset shard whose fields differ in length", "refused")


@pytest.mark.parametrize(
    ("flag", "match"),
    [
        (["--seed", "-1"], "--seed must be a whole number"),
        (["--lateral", "1e6"], "--lateral must be a number in"),
        (["--lateral", "nan"], "--lateral must be a number in"),
        (["--heading-spread", "-3"], "--heading-spread must be"),
    ],
)
def test_collect_settings_out_of_range_are_one_line_errors(tmp_path, capsys, flag, match) -> None:
    args = [
        "data",
        "collect",
        "--family",
        "corridor",
        "--split",
        "train",
        "--frames",
        "4",
        "--out",
        str(tmp_path / "o"),
        *flag,
    ]
    tally("inputs", "data collect flags out of range (seed, lateral, NaN)", "tried")
    assert match in _one_line_error(args, capsys)
    assert not (tmp_path / "o").exists()
    tally("inputs", "data collect flags out of range (seed, lateral, NaN)", "refused")


def test_a_mixed_family_file_collects_like_the_mixed_name(tmp_path) -> None:
    from rlnav.world.config import envs_dir

    by_file = collect(
        CollectConfig(str(envs_dir() / "mixed.yaml"), "train", 6, 0, **SMALL),
        tmp_path / "f",
        console=QUIET,
    )
    by_name = collect(CollectConfig("mixed", "train", 6, 0, **SMALL), tmp_path / "n", console=QUIET)
    for f in ("rgb", "family", "label"):
        assert np.array_equal(
            FrameDataset.open(by_file).field(f), FrameDataset.open(by_name).field(f)
        )


def test_an_output_under_a_file_is_a_one_line_error(tmp_path, capsys) -> None:
    (tmp_path / "a-file").write_text("x")
    args = ["data", "collect", "--family", "corridor", "--split", "train", "--frames", "4"]
    tally("faults", "an output folder under a file", "injected")
    err = _one_line_error([*args, "--out", str(tmp_path / "a-file" / "sub")], capsys)
    assert "a-file/sub" in err and "Not a directory" in err
    assert (tmp_path / "a-file").read_text() == "x"  # nothing already there is lost
    tally("faults", "an output folder under a file", "survived")


@pytest.mark.parametrize("resume", [False, True])
def test_a_kill_during_the_first_meta_write_leaves_a_folder_collect_accepts(
    tmp_path, resume
) -> None:
    out = tmp_path / "d"
    out.mkdir()
    (out / ".meta.x1y2.rlnav-tmp").write_text('{"form')  # what the kill left: a temporary only
    cfg = CollectConfig("corridor", "train", 8, 0, **SMALL)
    collect(cfg, out, resume=resume, console=QUIET)
    assert len(FrameDataset.open(out)) == 8 and not list(out.glob(".*.rlnav-tmp"))
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty and holds no dataset"):
        collect(cfg, tmp_path / "e", console=QUIET)
