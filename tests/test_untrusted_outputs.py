"""LeRobot processor files choose no code; outputs are regular files held by one writer; eval
workers are bounded and die with their parent (issue 23)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rlnav.core.files import read_json
from rlnav.lerobot_policy.trusted_files import check_pretrained_folder, check_processor_file
from rlnav.runs.schema import RunError
from tests.reliability import tally

PRE = {
    "name": "policy_preprocessor",
    "steps": [
        {"registry_name": "rename_observations_processor", "config": {"rename_map": {}}},
        {"registry_name": "to_batch_processor", "config": {}},
        {"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": None}},
        {
            "registry_name": "normalizer_processor",
            "config": {"eps": 1e-08, "features": {}, "norm_map": {}},
            "state_file": "policy_preprocessor_step_3_normalizer_processor.safetensors",
        },
    ],
}
POST = {
    "name": "policy_postprocessor",
    "steps": [{"registry_name": "device_processor", "config": {"device": "cpu"}}],
}


def _folder(tmp_path: Path, pre: dict) -> Path:
    folder = tmp_path / "pretrained_model"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"type": "rlnav_bc"}))
    (folder / "policy_preprocessor.json").write_text(json.dumps(pre))
    (folder / "policy_postprocessor.json").write_text(json.dumps(POST))
    (folder / "policy_preprocessor_step_3_normalizer_processor.safetensors").write_bytes(b"x")
    return folder


def test_the_processor_files_rlnav_writes_pass(tmp_path: Path) -> None:
    check_pretrained_folder(_folder(tmp_path, PRE))


@pytest.mark.parametrize(
    ("step", "message"),
    [
        ({"class": "os.system", "config": {"command": "touch PWNED"}}, "key 'class' is not"),
        ({"class": "evilpkg.mod:Net"}, "key 'class' is not"),
        ({"registry_name": "evil_step"}, "'evil_step' is not one of the steps"),
        ({"registry_name": ["device_processor"]}, "is not one of the steps"),
        ({"registry_name": "device_processor", "config": [1]}, "'config' must be an object"),
        ({"registry_name": "normalizer_processor", "state_file": "../../x.safetensors"},
         "'state_file' must be a .safetensors file name"),
        ({"registry_name": "normalizer_processor", "state_file": "/etc/passwd"},
         "'state_file' must be a .safetensors file name"),
        ({"registry_name": "normalizer_processor", "state_file": "absent.safetensors"},
         "is not a file in"),
        ("device_processor", "expected an object"),
    ],
)
def test_a_processor_step_that_names_code_or_a_path_is_refused(
    tmp_path: Path, step: object, message: str
) -> None:
    pre = {**PRE, "steps": [step, *PRE["steps"]]}
    folder = _folder(tmp_path, pre)
    tally("files", "a LeRobot processor file naming a class or a path", "tried")
    with pytest.raises(RunError, match=message) as err:
        check_pretrained_folder(folder)
    tally("files", "a LeRobot processor file naming a class or a path", "refused")
    assert "policy_preprocessor.json: step 0" in str(err.value)
    assert "\n" not in str(err.value)


def test_a_state_file_linked_out_of_the_folder_is_refused(tmp_path: Path) -> None:
    folder = _folder(tmp_path, PRE)
    outside = tmp_path / "outside.safetensors"
    outside.write_bytes(b"x")
    state = folder / "policy_preprocessor_step_3_normalizer_processor.safetensors"
    state.unlink()
    state.symlink_to(outside)
    with pytest.raises(RunError, match="is not a file in"):
        check_pretrained_folder(folder)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[" * 100_000 + "]" * 100_000, "nested"),
        ("[" * 40 + "]" * 40, "nested more than 32"),
        ('{"name": "x", "steps": []}', "1 to 16 steps"),
        ('{"name": 3, "steps": [{}]}', "'name' must be a string"),
        ('{"name": "x", "steps": [], "extra": 1}', "expected an object with keys"),
        ("not json", "not valid JSON"),
    ],
)
def test_malformed_processor_json_is_one_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "policy_preprocessor.json"
    path.write_text(text)
    with pytest.raises(RunError, match=message) as err:
        check_processor_file(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_read_json_bounds_size_encoding_and_kind(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    big.write_text("[" + "1," * 1000 + "1]")
    with pytest.raises(ValueError, match="bytes; expected a JSON file under 100"):
        read_json(big, max_bytes=100)
    utf16 = tmp_path / "u16.json"
    utf16.write_bytes('{"a": 1}'.encode("utf-16"))
    with pytest.raises(ValueError, match="not UTF-8"):
        read_json(utf16)
    with pytest.raises(ValueError, match="no such file"):
        read_json(tmp_path)
    assert read_json(big) == [1] * 1001


def test_a_policy_config_of_another_type_is_refused(tmp_path: Path) -> None:
    folder = _folder(tmp_path, PRE)
    (folder / "config.json").write_text(json.dumps({"type": "act"}))
    with pytest.raises(RunError, match="key 'type' must be 'rlnav_bc', not 'act'"):
        check_pretrained_folder(folder)


def test_a_fifo_at_the_output_path_is_refused_and_kept(tmp_path: Path) -> None:
    import os
    import stat

    from rlnav.core.files import atomic_write

    fifo = tmp_path / "summary.json"
    os.mkfifo(fifo)
    tally("faults", "a FIFO where a result file goes", "injected")
    with pytest.raises(OSError, match="not a regular file") as err:
        atomic_write(fifo, b"{}")
    assert err.value.filename == str(fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    tally("faults", "a FIFO where a result file goes", "survived")


def test_one_writer_per_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """While one process holds an --out, a second command on it is refused in one line and
    writes nothing there; the lock goes with its holder."""
    import subprocess
    import sys

    from rlnav.cli import main
    from rlnav.core.files import OutputBusy, hold_output

    out = tmp_path / "ev"
    with hold_output(out), pytest.raises(OutputBusy), hold_output(out):
        pass
    assert list(tmp_path.iterdir()) == []  # the lock file went with its holder
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time; from pathlib import Path; from rlnav.core.files import hold_output\n"
         f"with hold_output(Path({str(out)!r})):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        code = main(["eval", "straight", "--family", "corridor", "--episodes", "1",
                     "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and "another rlnav command is writing there" in err
        assert str(out) in err and len(err.strip().splitlines()) == 1
        assert not out.exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(["eval", "straight", "--family", "corridor", "--episodes", "1",
                 "--out", str(out)]) == 0


def test_worker_counts_are_bounded_by_the_cores(capsys: pytest.CaptureFixture[str]) -> None:
    import os

    from rlnav.cli import main

    cores = len(os.sched_getaffinity(0))
    assert main(["eval", "straight", "--episodes", "1", "--workers", str(cores + 1)]) == 2
    assert f"--workers must be 1 to {cores}" in capsys.readouterr().err


PARENT = """
import sys, time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from rlnav.core.process_env import die_with_parent
pool = ProcessPoolExecutor(2, get_context("spawn"), initializer=die_with_parent)
for f in [pool.submit(time.sleep, 0.1) for _ in range(4)]:
    f.result()  # both workers have run their initializer
busy = [pool.submit(time.sleep, 100) for _ in range(2)]  # as workers flying episodes are
time.sleep(0.5)
print("ready", flush=True)
time.sleep(120)
"""


def test_eval_workers_die_with_a_killed_parent(tmp_path: Path) -> None:
    """``rlnav eval --workers N``'s workers start with ``die_with_parent``: a ``kill -9`` of
    their parent leaves none running (they had stayed, about 0.9 GB each, with the resource
    tracker)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from rlnav.eval import run as eval_run

    called = []
    eval_run.die_with_parent, saved = (lambda: called.append(1)), eval_run.die_with_parent
    try:
        eval_run._init_worker([], reproducible=False)
    finally:
        eval_run.die_with_parent = saved
        eval_run._WORKER.clear()
    assert called == [1]  # the pool's initializer calls it first

    proc = subprocess.Popen(
        [sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    children = {
        int(k) for k in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    }
    assert len(children) >= 2
    tally("faults", "SIGKILL of the parent of rlnav eval's workers", "injected")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()

    def running(pid: int) -> bool:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return False
        return state != "Z"

    deadline = time.time() + 30
    while any(running(p) for p in children) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(running(p) for p in children)
    tally("faults", "SIGKILL of the parent of rlnav eval's workers", "survived")


def test_a_pool_left_by_an_exception_cancels_its_queue_and_ends_its_workers() -> None:
    """``stopped_on_exit`` (rlnav eval's and rlnav suite's closed-loop pools): Ctrl-C or
    ``SIGTERM`` while tasks are queued cancels them and ends the workers; a plain ``with
    pool:`` ran every queued task first (the suite's 24,400 episodes) before it let go."""
    import signal
    import time
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool
    from multiprocessing import get_context

    from rlnav.core.process_env import stopped_on_exit

    pool = ProcessPoolExecutor(2, get_context("spawn"))
    with pytest.raises(KeyboardInterrupt), stopped_on_exit(pool):
        futures = [pool.submit(time.sleep, 60) for _ in range(40)]  # 20 minutes of work
        workers = list(pool._processes.values())  # both started by the first two submits
        raise KeyboardInterrupt
    # Ended by the signal, at once: a worker let go only by the pool's shutdown finishes the
    # tasks already handed to it first (it exits 0, after a minute here). The pool's thread
    # reaps them too, so an exit code shows once that thread has stored it (w.join() can
    # return before).
    deadline = time.monotonic() + 30
    while any(w.exitcode is None for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(workers) == 2 and [w.exitcode for w in workers] == [-signal.SIGTERM] * 2
    for f in futures:  # nothing ran to its end
        assert f.cancelled() or isinstance(f.exception(timeout=30), BrokenProcessPool)

    pool = ProcessPoolExecutor(1, get_context("spawn"))
    with stopped_on_exit(pool):
        futures = [pool.submit(time.sleep, 0.01) for _ in range(5)]
    assert all(f.done() and not f.cancelled() for f in futures)  # left normally: all ran


def test_an_rlnav_process_skips_the_last_collections_after_its_other_exit_handlers(
    tmp_path: Path,
) -> None:
    """``skip_collections_at_exit`` (``rlnav``, a suite's units, the closed loop's workers):
    the exit handlers registered after it still run, before it, and the interpreter's last
    collections are skipped: a cycle left at exit is no longer collected (its ``__del__``,
    which the interpreter ran at exit before, does not run)."""
    import subprocess
    import sys

    script = tmp_path / "child.py"
    script.write_text(
        "import atexit, gc, sys\n"
        "from rlnav.core.process_env import skip_collections_at_exit\n"
        "if sys.argv[1] == 'skip':\n"
        "    skip_collections_at_exit()\n"
        "frozen = gc.get_freeze_count()\n"
        "atexit.register(lambda: print('handler', gc.get_freeze_count() - frozen, flush=True))\n"
        "class Cycle:\n"
        "    def __del__(self):\n"
        "        print('collected', flush=True)\n"
        "c = Cycle()\n"
        "c.me = c\n"
        "del c\n"
        "gc.disable()\n"
    )
    said = {
        way: subprocess.run(
            [sys.executable, str(script), way], capture_output=True, text=True, check=True
        ).stdout.split("\n")
        for way in ("skip", "plain")
    }
    assert said["plain"][:2] == ["handler 0", "collected"]
    assert said["skip"][:2] == ["handler 0", ""]  # nothing frozen yet when the handler ran


def _png_header_only(path: Path, width: int, height: int) -> None:
    """A PNG whose header declares ``width`` x ``height`` 8-bit grey pixels and whose data is a
    few bytes: what a decompression bomb looks like to a reader that trusts the header."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")
    )


def test_an_image_declaring_too_many_pixels_is_refused_before_decoding(tmp_path: Path) -> None:
    import resource

    from rlnav.data.rgbd import MAX_IMAGE_PIXELS, RGBDImportError, _read_pair

    bomb = tmp_path / "rgb.png"
    _png_header_only(bomb, 60_000, 60_000)  # 3.6e9 pixels
    depth = tmp_path / "depth.png"
    _png_header_only(depth, 64, 48)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(RGBDImportError, match=f"at most {MAX_IMAGE_PIXELS:,} are decoded"):
        _read_pair(bomb, depth, 5000.0, "plain")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 100_000  # KiB


@pytest.mark.parametrize(
    ("algo", "recipe", "message"),
    [
        ("ppo", {"family": "corridor"}, "a ppo run records no supervised dataset; give --data"),
        ("bc", {}, "a bc run records no supervised dataset; give --data"),
        ("supervised", {"family": "../elsewhere/x.yaml", "data_seed": 0},
         "is not a built-in family name"),
    ],
)
def test_eval_offline_without_data_writes_nowhere_a_file_names(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], algo: str, recipe: dict, message: str
) -> None:
    """``rlnav eval-offline RUN`` without ``--data`` collects the run's family's frames under
    ``data/``: a BC or PPO run was a KeyError traceback, and a recipe family naming a path
    made it write 2,000 frames where the path points (issues 23 and 24)."""
    import os

    from rlnav.cli import main
    from rlnav.runs.schema import base_record

    run = tmp_path / "run"
    run.mkdir()
    record = base_record(algo, "direct-rgb", 0, recipe, {}, "test", {})
    record["finished"] = True
    (run / "config.json").write_text(json.dumps(record))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["eval-offline", str(run)]) == 2
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no data/, no elsewhere/
