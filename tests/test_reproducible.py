"""The reproducible mode: weights that do not depend on how the CPU's libraries dispatch.

A second machine kind is not at hand in a test, so the test changes what differs between
machines from outside, in the environment: ATen's kernel capability, MKL's code branch and
oneDNN's instruction set, as another CPU would choose them. In reproducible mode (the default of
``rlnav train``) the weights stay byte-identical; with ``--fast`` the same changes alter them,
which shows the check can fail.
"""

import json
import os
import subprocess
import sys

import pytest
import torch
from rich.console import Console

from rlnav.data.collect import CollectConfig, collect

QUIET = Console(quiet=True)
OTHER_CPU = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "AVX", "ONEDNN_MAX_CPU_ISA": "SSE41"}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("repro")
    collect(CollectConfig("corridor", "train", 48, 0), root / "train", console=QUIET)
    collect(CollectConfig("corridor", "val", 16, 1), root / "val", console=QUIET)
    return root


def _train(data, out, extra_env, *flags):
    env = {k: v for k, v in os.environ.items() if k not in OTHER_CPU} | extra_env
    settings = {
        "train_data": data / "train",
        "val_data": data / "val",
        "epochs": 1,
        "stage1_epochs": 1,
        "batch_size": 16,
        "features_dim": 16,
        "threads": 1,
    }
    sets = [a for k, v in settings.items() for a in ("--set", f"{k}={v}")]
    cmd = [sys.executable, "-m", "rlnav.cli", "train", "--algo", "supervised"]
    cmd += ["--backbone", "two-stage", "--out", str(out), *sets, *flags]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return (out / "model.safetensors").read_bytes(), json.loads((out / "config.json").read_text())


@pytest.mark.expensive
def test_reproducible_mode_is_immune_to_the_cpu_dispatch(data, tmp_path) -> None:
    here, cfg = _train(data, tmp_path / "a", {})
    # and glibc's own allocator there: the kept freed memory must not change the weights
    there, cfg_b = _train(data, tmp_path / "b", OTHER_CPU | {"RLNAV_KEEP_FREED_MEMORY": "0"})
    assert here == there
    machine = cfg["machine"]
    assert machine["reproducible_mode"] and not machine["mkldnn_enabled"]
    assert machine["env"]["ATEN_CPU_CAPABILITY"] == "avx2" and machine["cpu_vendor"]
    assert machine["env"]["MKL_CBWR"] == "COMPATIBLE" and machine["env"]["MKL_DYNAMIC"] == "FALSE"
    assert cfg_b["machine"]["env"]["ONEDNN_MAX_CPU_ISA"] == "SSE41"  # recorded as found

    fast_here, fast_cfg = _train(data, tmp_path / "c", {}, "--fast")
    fast_there, _ = _train(data, tmp_path / "d", OTHER_CPU, "--fast")
    assert fast_here != fast_there  # without the mode the dispatch changes the weights
    assert not fast_cfg["machine"]["reproducible_mode"] and fast_cfg["machine"]["mkldnn_enabled"]


def test_torch_settings_are_scoped() -> None:
    from rlnav.core.torch_setup import torch_settings

    before = (
        torch.get_num_threads(),
        torch.are_deterministic_algorithms_enabled(),
        torch.backends.mkldnn.enabled,
        torch._C._get_nnpack_enabled(),
    )
    with torch_settings(1, deterministic=not before[1], reproducible=True) as machine:
        assert torch.get_num_threads() == 1 and machine["torch_threads"] == 1
        assert torch.are_deterministic_algorithms_enabled() == (not before[1])
        assert not torch.backends.mkldnn.enabled and not torch._C._get_nnpack_enabled()
    after = (
        torch.get_num_threads(),
        torch.are_deterministic_algorithms_enabled(),
        torch.backends.mkldnn.enabled,
        torch._C._get_nnpack_enabled(),
    )
    assert after == before


def test_training_leaves_the_process_settings_as_they_were(data, tmp_path) -> None:
    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised

    torch.set_num_threads(2)
    deterministic = torch.are_deterministic_algorithms_enabled()
    cfg = load_config(
        overrides={
            "train_data": str(data / "train"),
            "val_data": str(data / "val"),
            "epochs": 1,
            "features_dim": 8,
            "threads": 1,
        }
    )
    run = train_supervised("direct-rgb", 0, tmp_path / "r", cfg, console=QUIET)
    assert torch.get_num_threads() == 2
    assert torch.are_deterministic_algorithms_enabled() == deterministic
    assert torch.backends.mkldnn.enabled
    machine = json.loads((run / "config.json").read_text())["machine"]
    assert machine["torch_threads"] == 1 and "cpu_capability" in machine


_FAULTS = """
import ctypes, resource
from rlnav.core.process_env import keep_freed_memory
kept = keep_freed_memory()
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.free.argtypes = ctypes.c_void_p, [ctypes.c_void_p]
def block():  # what a training step does with its large buffers: malloc, write, free
    p = libc.malloc(64 << 20)
    ctypes.memset(p, 1, 64 << 20)
    libc.free(p)
block()  # once: the heap grows to hold it
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    block()
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_kept_freed_memory_is_not_faulted_in_again() -> None:
    """With glibc's defaults every 64 MiB block is mapped afresh and each of its pages faulted
    in when written (16,384 pages of 4 KiB a block); with ``keep_freed_memory`` the next block
    reuses the first's pages."""
    counts = {}
    for keep in ("1", "0"):
        env = os.environ | {"RLNAV_KEEP_FREED_MEMORY": keep}
        out = subprocess.run(
            [sys.executable, "-c", _FAULTS], env=env, capture_output=True, text=True, check=True
        ).stdout.split()
        counts[keep] = (out[0], int(out[1]))
    assert counts["1"][0] == "True" and counts["0"][0] == "False"
    assert counts["0"][1] > 10 * 16_000  # every block's pages, again
    assert counts["1"][1] < 16_000  # fewer than one block's


@pytest.mark.expensive
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_bench_prices_the_kept_memory_against_glibcs_default(tmp_path) -> None:
    """``rlnav bench perception``'s allocator rows: the same training in a child process each
    way, their rates and CPU times, the kernel's share of the CPU time, and the minor page
    faults, which the kept freed memory lowers (a count, not a time: the kernel's share, a time,
    came out reversed once when the test ran beside others, 0.220 kept against 0.215)."""
    from rlnav.bench.stages import allocator_rates

    collect(CollectConfig("corridor", "train", 128, 0), tmp_path / "train", console=QUIET)
    collect(CollectConfig("corridor", "val", 128, 1), tmp_path / "val", console=QUIET)
    # one run each way (the bench alternates two)
    got = allocator_rates(tmp_path, threads=1, frames=128, epochs=1, attempts=1)
    for mode in ("kept freed memory", "glibc's default allocator"):
        assert got[f"stage1 training samples/s ({mode})"] > 0
        assert got[f"training CPU s, one run ({mode})"] > 0
        assert 0 < got[f"training CPU share in the kernel ({mode})"] < 1
    faults = "training minor page faults, one run ({})"
    # measured 268k against 858k on this training, alone on the machine
    kept, default = (faults.format(m) for m in ("kept freed memory", "glibc's default allocator"))
    assert got[kept] < 0.75 * got[default]
    assert got["training CPU time gain (glibc's default / kept)"] == pytest.approx(
        got["training CPU s, one run (glibc's default allocator)"]
        / got["training CPU s, one run (kept freed memory)"]
    )
    assert got["stage2 kept-memory gain (kept / glibc's default)"] == pytest.approx(
        got["stage2 training samples/s (kept freed memory)"]
        / got["stage2 training samples/s (glibc's default allocator)"]
    )
