"""A real full disk (a small tmpfs) and a real unwritable folder (immutable, so that root is
refused too): one line on stderr, exit 2, nothing half-written, what was there kept.

Both need root's mount and chattr; where the machine does not allow them the tests skip."""

import subprocess
from pathlib import Path

import pytest

from rlnav.cli import main
from rlnav.data.format import FrameDataset
from tests.reliability import tally

from .kill import temporaries, whole_files

COLLECT = ("data", "collect", "--family", "corridor", "--split", "train", "--seed", "0")


@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB file system (tmpfs) at ``tmp_path/disk``."""
    disk = tmp_path / "disk"
    disk.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small file system here: {done.stderr.decode().strip()}")
    yield disk
    subprocess.run(["umount", "--lazy", str(disk)], check=True)  # lazy: a writer may hold a file


@pytest.fixture
def frozen_folder(tmp_path):
    """A function making a folder immutable (``chattr +i``: no one may add, remove or rename
    its entries, root included); undone at teardown."""
    made: list[Path] = []

    def freeze(folder: Path) -> Path:
        done = subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
        if done.returncode != 0:
            pytest.skip(f"cannot make a folder immutable here: {done.stderr.decode().strip()}")
        made.append(folder)
        return folder

    yield freeze
    for folder in made:
        subprocess.run(["chattr", "-i", str(folder)], check=True)


def _one_line(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for word in words:
        assert word in err, err
    return err


def test_collect_onto_a_full_disk_is_one_line_and_keeps_the_dataset_there(
    small_disk, capsys
) -> None:
    case = "a full disk (a real 256 KiB file system) under data collect"
    tally("faults", case, "injected")
    small = small_disk / "small"
    assert main([*COLLECT, "--frames", "8", "--size", "32x40", "--out", str(small)]) == 0
    capsys.readouterr()
    big = small_disk / "big"
    assert main([*COLLECT, "--frames", "256", "--out", str(big)]) == 2
    _one_line(capsys, str(big), "No space left on device")
    assert len(FrameDataset.open(small)) == 8  # what was there is whole
    assert temporaries(small_disk) == [] and whole_files(small_disk) == []
    tally("faults", case, "survived")


def test_training_onto_a_full_disk_is_one_line_and_leaves_no_temporary(
    small_disk, direct_rgb_run, capsys
) -> None:
    """The checkpoint is what fills the disk (torch's zip writer reports it as a RuntimeError,
    not as ENOSPC)."""
    case = "a full disk (a real 256 KiB file system) under train --algo supervised"
    tally("faults", case, "injected")
    data = direct_rgb_run.parent
    out = small_disk / "run"
    args = ["train", "--algo", "supervised", "--backbone", "direct-rgb", "--seed", "0"]
    args += ["--out", str(out), "--set", f"train_data={data / 'train'}"]
    args += ["--set", f"val_data={data / 'val'}", "--set", "epochs=1"]
    assert main(args) == 2
    _one_line(capsys, "No space left on device", str(out))
    assert temporaries(small_disk) == [] and whole_files(small_disk) == []
    tally("faults", case, "survived")


def test_an_unwritable_output_folder_is_one_line_and_loses_nothing(
    tmp_path, frozen_folder, capsys
) -> None:
    case = "an unwritable output folder (immutable, refused to root too)"
    tally("faults", case, "injected")
    parent = tmp_path / "kept"
    small = parent / "small"
    assert main([*COLLECT, "--frames", "8", "--size", "32x40", "--out", str(small)]) == 0
    capsys.readouterr()
    frozen_folder(parent)
    new = parent / "new"
    assert main([*COLLECT, "--frames", "8", "--size", "32x40", "--out", str(new)]) == 2
    _one_line(capsys, str(new), "not permitted")
    assert sorted(p.name for p in parent.iterdir()) == ["small"]
    assert len(FrameDataset.open(small)) == 8 and whole_files(parent) == []
    tally("faults", case, "survived")
