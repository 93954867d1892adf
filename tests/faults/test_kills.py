"""SIGKILL at seeded random moments of long commands: ``--resume`` ends with the artefacts of
an uninterrupted run, and no half-written file is ever left under a final name."""

import numpy as np
import pytest

from .kill import kill_and_check, moments, rlnav, temporaries, timed

pytestmark = pytest.mark.expensive


def test_collect_killed_at_random_moments_resumes_to_the_same_frames(tmp_path) -> None:
    base = (
        "data",
        "collect",
        "--family",
        "corridor",
        "--split",
        "train",
        "--frames",
        "96",
        "--size",
        "32x40",
        "--frames-per-shard",
        "16",
        "--seed",
        "4",
    )
    whole = timed((*base, "--out", str(tmp_path / "whole")))
    out = tmp_path / "killed"
    for after in moments(1, 1.0, whole, 2):  # two kills, then the resume
        args = (*base, "--out", str(out), "--resume")
        kill_and_check("SIGKILL of rlnav data collect", args, out, after)
    assert rlnav(*base, "--out", str(out), "--resume").returncode == 0
    for shard in sorted((tmp_path / "whole").glob("shard-*")):
        assert {f.name for f in shard.iterdir()} == {f.name for f in (out / shard.name).iterdir()}
        for f in shard.glob("*.npy"):
            assert np.array_equal(np.load(f), np.load(out / shard.name / f.name)), f
        digest = (shard / "sha256").read_text()  # written with the shard, the same after kills
        assert digest == (out / shard.name / "sha256").read_text()
    assert temporaries(out) == []


def test_supervised_training_killed_at_random_moments_resumes_to_the_same_weights(tmp_path):
    data = tmp_path / "data"
    for split, n, seed in (("train", 48, 0), ("val", 16, 1)):
        assert (
            rlnav(
                "data",
                "collect",
                "--family",
                "corridor",
                "--split",
                split,
                "--frames",
                str(n),
                "--seed",
                str(seed),
                "--size",
                "32x40",
                "--out",
                str(data / split),
            ).returncode
            == 0
        )
    base = (
        "train",
        "--algo",
        "supervised",
        "--backbone",
        "direct-rgb",
        "--seed",
        "3",
        "--set",
        f"train_data={data / 'train'}",
        "--set",
        f"val_data={data / 'val'}",
        "--set",
        "epochs=4",
        "--set",
        "batch_size=16",
        "--set",
        "features_dim=16",
    )
    whole = timed((*base, "--out", str(tmp_path / "whole")))
    out = tmp_path / "killed"
    for after in moments(2, 2.0, whole, 1):  # one kill: a training costs most of this suite
        args = (*base, "--out", str(out), "--resume")
        kill_and_check("SIGKILL of rlnav train --algo supervised", args, out, after)
    done = rlnav(*base, "--out", str(out), "--resume")
    assert done.returncode == 0, done.stderr
    assert (out / "model.safetensors").read_bytes() == (
        tmp_path / "whole" / "model.safetensors"
    ).read_bytes()
    assert temporaries(out) == []
