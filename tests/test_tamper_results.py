"""The generic tamperer (tests/tamper.py) on the files commands read back from other commands:
``eval_test.json`` (``rlnav paper-table``) and a machine record (``rlnav doctor --against``).
Each is refused in one line naming the file, or read with the pristine file's result."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from rlnav.world.config import ConfigError
from tests.tamper import Verdict, json_file_cases, report, run_command

pytestmark = pytest.mark.expensive


@pytest.fixture(scope="module")
def seeds_folder(direct_rgb_run, tmp_path_factory) -> Path:
    """A paper-table folder: one run, ``direct-rgb-seed0``, with its eval_test.json."""
    from rich.console import Console

    from rlnav.data.collect import CollectConfig, collect
    from rlnav.eval.offline import evaluate_run

    root = tmp_path_factory.mktemp("table")
    data = collect(CollectConfig("corridor", "test", 8, 5, height=32, width=40), root / "test",
                   console=Console(quiet=True))
    run = root / "runs" / "direct-rgb-seed0"
    evaluate_run(str(direct_rgb_run), data, run)
    return root / "runs"


def test_paper_table_of_tampered_results(seeds_folder, tmp_path, capsys) -> None:
    """``rlnav paper-table`` read each eval_test.json with json.loads and used it unchecked
    (a KeyError without 'variant', a TypeError on a text accuracy, 5000% from 50)."""
    from rlnav.runs import RunError

    rel = Path("direct-rgb-seed0") / "eval_test.json"
    verdict = Verdict()

    def table(folder: Path) -> bytes:
        out = folder.parent / "table"
        code, _, err = run_command(["paper-table", str(folder), "--out", str(out)], capsys)
        lines = err.strip().splitlines()
        if code == 2 and len(lines) == 1 and "Traceback" not in err:
            raise RunError(lines[0])
        assert code == 0, err[-300:]
        return (out / "table.json").read_bytes()

    copy = tmp_path / "t" / "runs"
    expected = table(seeds_folder)
    for name, data in json_file_cases(seeds_folder / rel, 2):
        shutil.rmtree(copy.parent, ignore_errors=True)
        shutil.copytree(seeds_folder, copy)
        (copy / rel).write_bytes(data)
        verdict.judge(f"eval_test.json: {name}", copy, lambda: table(copy), expected)
    verdict.counts["commands"] = verdict.counts["tried"]  # each case is read by the command
    report(verdict, "an eval_test.json read by rlnav paper-table (catalogue)")


def test_doctor_against_a_tampered_machine_record(tmp_path) -> None:
    """``rlnav doctor --against FILE``: a record nested deep was a RecursionError, a ``cpu``
    that is not an object an AttributeError."""
    from rlnav.repro import goldens

    pristine = tmp_path / "record.json"
    pristine.write_text(json.dumps({"digests": goldens.committed(), "made": "here",
                                    "cpu": {"model": "AMD"}}))
    verdict = Verdict()

    def read(path: Path) -> tuple[dict[str, str], str]:
        try:
            return goldens.read_goldens(path)
        except ValueError as exc:  # what the command prints, after "--against "
            raise ConfigError(str(exc)) from None

    expected = read(pristine)
    for name, data in json_file_cases(pristine, 2):
        path = tmp_path / "t" / "record.json"
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(data)
        partial = name.startswith("digests.") and name.endswith(" deleted")
        if name.startswith("made ") or partial:
            continue  # a machine's name is shown as written; a record may hold some layers
        verdict.judge(f"record: {name}", path, lambda p=path: read(p), expected)
    report(verdict, "a machine record read by rlnav doctor --against (catalogue)")
