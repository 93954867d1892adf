"""Atomic writes and the sweep of temporaries killed writers leave (rlnav.files)."""

import numpy as np
import pytest

from rlnav.cli import main
from rlnav.files import atomic_write, is_temporary, sweep_temporaries


def test_a_failed_atomic_write_keeps_the_old_file_and_leaves_nothing(tmp_path) -> None:
    path = tmp_path / "summary.json"
    atomic_write(path, b"old")

    with pytest.raises(TypeError):
        atomic_write(path, "not bytes")  # type: ignore[arg-type]
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    atomic_write(path, b"new")
    assert path.read_bytes() == b"new"


@pytest.mark.parametrize(
    ("name", "temporary"),
    [
        (".summary.json.tmp", True),  # fixed-name writers (csv, checkpoints)
        (".summary.json.k2j3_x.tmp", True),  # mkstemp's
        (".closed_loop.png.tmp.png", True),  # matplotlib needs the suffix
        (".episode.tmp.mp4", True),
        (".shard-00003.a8f_q.tmp", True),
        ("summary.json.tmp", False),  # not hidden: a user's
        (".tmp", False),
        (".gitignore", False),
        (".hidden.tmpl", False),
    ],
)
def test_which_names_are_temporaries(tmp_path, name, temporary) -> None:
    assert is_temporary(tmp_path / name) is temporary


def test_sweep_removes_temporaries_only(tmp_path) -> None:
    out = tmp_path / "run"
    keep = [out / "config.json", out / ".notes", out / "last" / "state.json", out / "x.tmp"]
    keep += [out / ".git" / ".index.abc.tmp"]  # hidden folders that are no temporary: not entered
    keep += [tmp_path / ".other.abc.tmp"]  # another output's temporary beside this one
    gone = [out / ".config.json.abc.tmp", out / "last" / ".optimizer.pt.tmp"]
    gone += [out / "plots" / ".curve.png.tmp.png", tmp_path / ".run.q1w2.tmp"]
    for p in keep + gone:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
    shard = out / ".shard-00001.zz.tmp"  # a temporary folder, with its files
    (shard / "depth.npy").parent.mkdir(parents=True)
    np.save(shard / "depth.npy", np.zeros(3))
    removed = sweep_temporaries(out)
    assert sorted(removed) == sorted([*gone, shard])
    assert all(p.exists() for p in keep)
    assert not any(p.exists() for p in [*gone, shard])
    assert sweep_temporaries(out) == []
    assert sweep_temporaries(tmp_path / "absent" / "run") == []


def test_a_command_sweeps_what_a_killed_run_left_at_its_out(tmp_path) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    left = [out / ".meta.k2j3.tmp", tmp_path / ".ds.abc123.tmp"]  # collect's and import's
    for p in left:
        p.write_text("half")
    args = ["data", "collect", "--family", "corridor", "--split", "train", "--frames", "4"]
    assert main([*args, "--size", "32x40", "--out", str(out)]) == 0
    assert not any(p.exists() for p in left)
    assert (out / "meta.json").is_file()
