"""SIGKILL at seeded random moments of long commands: ``--resume`` ends with the artefacts of
an uninterrupted run, and no half-written file is ever left under a final name."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.expensive
RNG = np.random.default_rng(20261215)  # the moments of the kills
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def _rlnav(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "rlnav.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=ENV)


def _killed(args: tuple[str, ...], after_s: float) -> int:
    """Run the command and SIGKILL it ``after_s`` seconds in (its return code, -9 if killed)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rlnav.cli", *args],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        proc.wait(timeout=after_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    return proc.returncode


def whole_files(root: Path) -> list[str]:
    """The files under final names (not dot-prefixed temporaries) that do not read back."""
    from safetensors.torch import load_file

    bad = []
    for path in root.rglob("*"):
        if not path.is_file() or any(part.startswith(".") for part in path.relative_to(root).parts):
            continue
        try:
            if path.suffix == ".json":
                json.loads(path.read_text())
            elif path.suffix == ".npy":
                np.load(path, allow_pickle=False)
            elif path.suffix == ".safetensors":
                load_file(str(path))
            elif path.suffix == ".png":
                import cv2

                assert cv2.imread(str(path)) is not None
        except Exception as exc:  # any failure to read back is the finding
            bad.append(f"{path}: {exc}")
    return bad


def _timed(args: tuple[str, ...]) -> float:
    t0 = time.perf_counter()
    done = _rlnav(*args)
    assert done.returncode == 0, done.stderr
    return time.perf_counter() - t0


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
    whole = _timed((*base, "--out", str(tmp_path / "whole")))
    out = tmp_path / "killed"
    for after in sorted(RNG.uniform(1.0, whole, 2)):  # two kills, then the resume
        _killed((*base, "--out", str(out), "--resume"), after)
        if out.exists():
            assert whole_files(out) == []
    assert _rlnav(*base, "--out", str(out), "--resume").returncode == 0
    for shard in sorted((tmp_path / "whole").glob("shard-*")):
        for f in shard.iterdir():
            assert np.array_equal(np.load(f), np.load(out / shard.name / f.name)), f
    assert not list(out.glob(".*tmp"))


def test_supervised_training_killed_at_random_moments_resumes_to_the_same_weights(tmp_path):
    data = tmp_path / "data"
    for split, n, seed in (("train", 48, 0), ("val", 16, 1)):
        assert (
            _rlnav(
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
    whole = _timed((*base, "--out", str(tmp_path / "whole")))
    out = tmp_path / "killed"
    for after in RNG.uniform(2.0, whole, 1):  # one kill: a training costs most of this suite
        _killed((*base, "--out", str(out), "--resume"), after)
        if out.exists():
            assert whole_files(out) == []
    done = _rlnav(*base, "--out", str(out), "--resume")
    assert done.returncode == 0, done.stderr
    assert (out / "model.safetensors").read_bytes() == (
        tmp_path / "whole" / "model.safetensors"
    ).read_bytes()
