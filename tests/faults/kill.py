"""What the kill tests share: run an rlnav command, SIGKILL it at a moment, check what it left."""

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rlnav.core.files import is_temporary
from tests.reliability import tally


def moments(seed: int, low: float, high: float, n: int) -> list[float]:
    """``n`` kill moments in [low, high) seconds, sorted, seeded by each test's own ``seed``."""
    return sorted(np.random.default_rng([20261215, seed]).uniform(low, max(high, low + 1), n))


ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def rlnav(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``rlnav ARGS`` in a child process (in ``cwd``, made if missing)."""
    cmd = _command(args, cwd)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=ENV, cwd=cwd)


def killed(
    args: tuple[str, ...], after_s: float, cwd: Path | None = None, since: Path | None = None
) -> int:
    """Run the command (in ``cwd``, made if missing) and SIGKILL it ``after_s`` seconds in, or
    ``after_s`` seconds after the file ``since`` appears (its return code, -9 if killed)."""
    proc = _start(args, cwd, subprocess.DEVNULL)
    if since is not None:
        _wait_for(since, proc)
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


def temporaries(root: Path) -> list[Path]:
    """Temporaries (rlnav.core.files) left anywhere under ``root``."""
    return [p for p in Path(root).rglob(".*") if is_temporary(p)]


def kill_and_check(
    case: str,
    args: tuple[str, ...],
    out: Path,
    after_s: float,
    check: Callable[[Path], None] | None = None,
    cwd: Path | None = None,
    since: Path | None = None,
) -> int:
    """Kill ``args`` at ``after_s`` (after ``since`` appears, if given; see :func:`killed`) and
    check what it left: every file under a final name reads back (and ``check(out)`` holds).
    Counted in the reliability table when the kill landed, not when the command finished first.
    Returns the command's code (-9: killed)."""
    code = killed(args, after_s, cwd, since)
    landed = code == -signal.SIGKILL
    if landed:
        tally("faults", case, "injected")
    if out.exists():
        assert whole_files(out) == []
    if check is not None:
        check(out)
    if landed:
        tally("faults", case, "survived")
    return code


def timed(args: tuple[str, ...], cwd: Path | None = None) -> float:
    """Seconds ``rlnav ARGS`` took to finish (it must succeed)."""
    t0 = time.perf_counter()
    done = rlnav(*args, cwd=cwd)
    assert done.returncode == 0, done.stderr
    return time.perf_counter() - t0


def timed_after(args: tuple[str, ...], since: Path) -> float:
    """Seconds ``rlnav ARGS`` ran on after the file ``since`` appeared (it must succeed)."""
    proc = _start(args, None, subprocess.PIPE)
    _wait_for(since, proc)
    t0 = time.perf_counter()
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0 and since.exists(), err
    return time.perf_counter() - t0


def _start(args: tuple[str, ...], cwd: Path | None, stderr: int) -> subprocess.Popen:
    """``rlnav ARGS`` started in a child process (in ``cwd``, made if missing)."""
    cmd = _command(args, cwd)
    return subprocess.Popen(
        cmd, env=ENV, cwd=cwd, stdout=subprocess.DEVNULL, stderr=stderr, text=True
    )


def _wait_for(path: Path, proc: subprocess.Popen) -> None:
    """Until ``path`` exists or ``proc`` has ended."""
    while not path.exists() and proc.poll() is None:
        time.sleep(0.05)


def _command(args: tuple[str, ...], cwd: Path | None) -> list[str]:
    """The command line of ``rlnav ARGS``, its ``cwd`` made if missing."""
    if cwd is not None:
        cwd.mkdir(parents=True, exist_ok=True)
    return [sys.executable, "-m", "rlnav.cli", *args]
