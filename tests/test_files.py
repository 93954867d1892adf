"""Atomic writes and the sweep of temporaries killed writers leave (rlnav.core.files)."""

from pathlib import Path

import numpy as np
import pytest

from rlnav.cli import main
from rlnav.core.files import atomic_write, is_temporary, sweep_temporaries
from tests.reliability import tally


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
        (".dataset.rlnav-tmp", True),  # fixed-name writers (demos, BC checkpoints)
        (".dataset.rlnav-old", True),  # a folder's previous version while it is replaced
        (".summary.json.k2j3_x.rlnav-tmp", True),  # mkstemp's
        (".closed_loop.png.k2j3_x.rlnav-tmp.png", True),  # matplotlib needs the suffix
        (".episode.k2j3_x.rlnav-tmp.mp4", True),
        (".shard-00003.a8f_q.rlnav-tmp", True),
        (".summary.json.tmp", False),  # a user's (or another program's) own temporary
        (".notes.k2j3_x.tmp", False),
        ("summary.json.rlnav-tmp", False),  # not hidden
        (".rlnav-tmp", False),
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
    keep += [out / ".git" / ".index.abc.rlnav-tmp"]  # hidden folders (no temporary): not entered
    keep += [tmp_path / ".other.abc.rlnav-tmp"]  # another output's temporary beside this one
    keep += [out / ".mine.tmp", out / "notes" / ".draft.abc.tmp"]  # a user's own temporaries
    gone = [out / ".config.json.abc.rlnav-tmp", out / "last" / ".optimizer.pt.rlnav-tmp"]
    gone += [out / "plots" / ".curve.png.x.rlnav-tmp.png", tmp_path / ".run.q1w2.rlnav-tmp"]
    for p in keep + gone:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
    shard = out / ".shard-00001.zz.rlnav-tmp"  # a temporary folder, with its files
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
    left = [out / ".meta.k2j3.rlnav-tmp", tmp_path / ".ds.abc123.rlnav-tmp"]  # collect's, import's
    for p in left:
        p.write_text("half")
    args = ["data", "collect", "--family", "corridor", "--split", "train", "--frames", "4"]
    assert main([*args, "--size", "32x40", "--out", str(out)]) == 0
    assert not any(p.exists() for p in left)
    assert (out / "meta.json").is_file()


def test_a_full_disk_is_one_line_and_keeps_the_old_result(tmp_path, capsys, monkeypatch) -> None:
    """A full disk, as the writer meets it (ENOSPC from the write; tests/faults/test_full_disk.py
    fills a real one where the machine lets it mount one): one line, exit 2, the previous
    result untouched, no temporary."""
    import errno

    out = tmp_path / "worlds.json"
    out.write_text('{"old": true}')
    write_bytes = Path.write_bytes

    def full(self, data) -> int:
        if self.name.startswith("."):  # a temporary: the disk fills as it is written
            write_bytes(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        return write_bytes(self, data)

    monkeypatch.setattr(Path, "write_bytes", full)
    args = ["bench", "worlds", "--worlds", "1", "--families", "corridor", "--out", str(out)]
    tally("faults", "a full disk (ENOSPC) as a result is written", "injected")
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "worlds.json" in err[0]
    assert out.read_text() == '{"old": true}'
    assert [p.name for p in tmp_path.iterdir()] == ["worlds.json"]
    tally("faults", "a full disk (ENOSPC) as a result is written", "survived")


def test_a_folder_where_a_file_goes_is_one_line_naming_it(tmp_path, capsys) -> None:
    out = tmp_path / "worlds.json"
    (out / "kept").mkdir(parents=True)
    args = ["bench", "worlds", "--worlds", "1", "--families", "corridor", "--out", str(out)]
    tally("faults", "an existing folder where a result file goes", "injected")
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rlnav: error: {out}: a folder is there; expected a file name"]
    assert [p.name for p in tmp_path.rglob("*")] == ["worlds.json", "kept"]
    tally("faults", "an existing folder where a result file goes", "survived")


def test_written_files_get_the_mode_a_plain_open_gives(tmp_path) -> None:
    (tmp_path / "plain").write_bytes(b"1")
    atomic_write(tmp_path / "atomic", b"1")
    assert (tmp_path / "atomic").stat().st_mode == (tmp_path / "plain").stat().st_mode
