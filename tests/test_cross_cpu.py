"""The same worlds, frames, labels, flights, datasets and weights on every x86-64 CPU.

Another CPU can change rlnav's numbers in three places: numpy's SIMD loops of transcendental
functions (chosen per CPU at import), OpenBLAS's kernels (``np.linalg.norm``, ``np.dot``, ``@``)
and torch's vendor check in ``bernoulli_`` (dropout masks from MKL on Intel). These tests hold
each shut: the replacements compute the committed floats exactly; no code that makes a world,
frame, label or flight calls a dispatched numpy function or a BLAS routine; digests computed
with numpy's dispatch restricted equal the native ones and the committed goldens.
"""

from __future__ import annotations

import ast
import json
import math
import os
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from rlnav.core import libm
from rlnav.repro import goldens

ROOT = Path(__file__).resolve().parents[1]
NUMPY_LAYERS = (*goldens.WORLD_LAYERS, "flights", "agents", "dataset")


def _exact_fma(a: float, b: float, c: float) -> float:
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def test_libm_ufuncs_are_the_c_library_functions() -> None:
    """Elementwise, the scalar C functions (``math`` calls the same ones), any shape."""
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-20, 20, (2, 3, 700))
    pairs = {
        libm.sin: (math.sin, (x,)),
        libm.cos: (math.cos, (x,)),
        libm.exp: (math.exp, (x,)),
        libm.log: (math.log, (np.abs(x) + 1e-3,)),
        libm.arccos: (math.acos, (np.clip(x / 20, -1, 1),)),
        libm.arctan2: (math.atan2, (y, x)),
    }
    for fn, (ref, args) in pairs.items():
        got = fn(*args)
        assert got.shape == x.shape and got.dtype == np.float64
        want = np.array([ref(*v) for v in zip(*(a.ravel() for a in args), strict=True)])
        assert got.ravel().tobytes() == want.tobytes(), fn
    assert libm.arccos(np.float32([0.5, -1.0])).dtype == np.float32
    assert libm.arccos(np.float32([0.5]))[0] == np.float32(math.acos(0.5))


def test_small_products_are_the_haswell_kernels_rounding_on_any_cpu() -> None:
    """``apply_2x2`` is numpy's ``@`` with OpenBLAS's Haswell kernels, written out: fused for
    two or more points (gemm), unfused for one (gemv "T"), fused the other way round for a
    column-major matrix (gemv "N"); -0.0 comes out +0.0. ``norm2`` and ``dot2`` are unfused."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 7, 40):
        for turn in (0.0, 0.3, 2.5):
            m = np.array([[math.cos(turn), math.sin(turn)], [-math.sin(turn), math.cos(turn)]])
            pts = rng.uniform(-9, 9, (n, 2))
            pts[rng.random((n, 2)) < 0.1] = -0.0
            for matrix in (m, m.T):
                got = libm.apply_2x2(pts, matrix)
                for i, (x, y) in enumerate(pts):
                    for j in range(2):
                        a, b = float(matrix[0, j]), float(matrix[1, j])
                        if n >= 2:
                            want = _exact_fma(y, b, x * a)
                        elif matrix.flags.f_contiguous and not matrix.flags.c_contiguous:
                            want = _exact_fma(x, a, y * b)
                        else:
                            want = x * a + y * b
                        assert got[i, j] == want + 0.0 and math.copysign(1, got[i, j]) == (
                            math.copysign(1, want + 0.0)
                        )
    assert libm.apply_2x2(np.array([1.0, 2.0]), np.eye(2)).shape == (2,)
    with pytest.raises(ValueError, match="apply_2x2"):
        libm.apply_2x2(np.zeros((2, 3)), np.eye(2))
    v, w = rng.uniform(-9, 9, (2, 2))
    assert libm.norm2(v) == math.sqrt(v[0] * v[0] + v[1] * v[1])
    assert libm.dot2(v, w) == v[0] * w[0] + v[1] * w[1]


def test_dropout_mask_depends_on_the_seed_alone() -> None:
    """rlnav's dropout keeps an element when a float64 uniform from torch's generator is below
    1 - p, in memory order (ATen's own bernoulli loop, not MKL's VSL path that some torch
    versions take); where torch takes the loop it is ``nn.Dropout`` bit for bit, gradients and
    generator state too."""
    import torch
    from torch import nn

    from rlnav.perception.dropout import Dropout

    for p, shape in ((0.2, (16, 256)), (0.3, (5, 7, 9)), (0.5, (1, 1))):
        x = torch.randn(*shape, generator=torch.Generator().manual_seed(1))
        torch.manual_seed(7)
        want = x * ((torch.rand(shape, dtype=torch.float64) < 1 - p).to(x.dtype) / (1 - p))
        after_want = torch.rand(3)
        torch.manual_seed(7)
        got = Dropout(p)(x)
        assert torch.equal(got, want) and torch.equal(torch.rand(3), after_want)
        torch.manual_seed(7)
        loop = torch.empty(shape).bernoulli_(1 - p)
        torch.manual_seed(7)
        if torch.equal(loop, (torch.rand(shape, dtype=torch.float64) < 1 - p).float()):
            xg = x.clone().requires_grad_()
            torch.manual_seed(7)
            ref = nn.Dropout(p)(xg)
            ref.sum().backward()
            g_ref = xg.grad.clone()
            xg.grad = None
            torch.manual_seed(7)
            mine = Dropout(p)(xg)
            mine.sum().backward()
            assert torch.equal(ref, mine) and torch.equal(g_ref, xg.grad)
    layer = Dropout(0.3).eval()
    x = torch.ones(4, 4)
    assert layer(x) is x and isinstance(layer, nn.Dropout)
    assert torch.equal(Dropout(1.0)(x), torch.zeros(4, 4))


# numpy functions with loops chosen per CPU (numpy's own AVX2 / AVX-512 code; found with `nm`
# on _multiarray_umath: DOUBLE_exp_AVX512F, FLOAT_sin_AVX2, ...) that are not exact, and numpy
# functions that call BLAS.
DISPATCHED = {
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh",
    "arcsinh", "arccosh", "arctanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p",
    "cbrt", "power", "float_power", "logaddexp", "logaddexp2", "sinc",
}  # fmt: skip
BLAS = {"dot", "vdot", "inner", "matmul", "tensordot", "einsum", "convolve", "correlate"}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    found = []

    name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name

    def where(node: ast.AST) -> str:
        return f"{name}:{getattr(node, 'lineno', '?')}"

    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in ("np", "numpy")
            and node.attr in DISPATCHED | BLAS
        ):
            found.append(f"{where(node)}: np.{node.attr} (use rlnav.core.libm or math)")
        if isinstance(node, ast.Attribute) and node.attr == "dot":
            found.append(f"{where(node)}: .dot (BLAS; use rlnav.core.libm.dot2)")
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"{where(node)}: @ (BLAS; use rlnav.core.libm.apply_2x2)")
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            literal = isinstance(node.left, ast.Constant) and isinstance(node.right, ast.Constant)
            square = isinstance(node.right, ast.Constant) and node.right.value == 2
            if not (literal or square):
                found.append(f"{where(node)}: ** (np.power on arrays; square or use math.pow)")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            f = node.func
            is_linalg = isinstance(f.value, ast.Attribute) and f.value.attr == "linalg"
            if is_linalg and f.attr == "norm" and not any(k.arg == "axis" for k in node.keywords):
                found.append(f"{where(node)}: np.linalg.norm without axis (BLAS; libm.norm2)")
            elif is_linalg and f.attr != "norm":
                found.append(f"{where(node)}: np.linalg.{f.attr} (LAPACK/BLAS)")
    return found


def test_no_code_calls_a_cpu_dispatched_numpy_function_or_blas(tmp_path: Path) -> None:
    """rlnav's code (all of it but rlnav/core/libm.py, which wraps the C library) calls none of
numpy's
    CPU-dispatched transcendental functions, no BLAS and no ``**`` but squares: the AVX-512
    loops that changed worlds on an Intel machine cannot run on an AVX2 one, so this is what
    keeps them out where a test run here cannot see them. A square (``x ** 2``) is numpy's
    exact ``square``; ``np.linalg.norm`` with ``axis`` sums squares without BLAS."""
    found = []
    for path in sorted((ROOT / "rlnav").rglob("*.py")):
        if path.name != "libm.py":
            found += _violations(path)
    assert not found, "\n".join(found)
    probe = tmp_path / "probe.py"
    probe.write_text("np.exp(1.0)\na @ b\nx ** 3\nnp.linalg.norm(v)\nv.dot(w)\nx ** 2\n")
    assert len(_violations(probe)) == 5  # the check itself can fail (and passes squares)


SHIM = r"""
#include <stdint.h>
#include <stdio.h>
#include <unistd.h>
static int armed = 0;
void rlnav_arm_blas_guard(void) { armed = 1; }
static void blas_called(const char *name) {
    fprintf(stderr, "BLAS routine called: %s\n", name);
    fflush(stderr);
    _exit(97);
}
/* numpy's import checks its BLAS with a float32 dot of ones(2): answered here until armed */
float scipy_cblas_sdot64_(int64_t n, const float *x, int64_t incx, const float *y, int64_t incy) {
    if (armed) blas_called("scipy_cblas_sdot64_");
    float s = 0.0f;
    for (int64_t i = 0; i < n; i++) s += x[i * incx] * y[i * incy];
    return s;
}
"""


def _blas_symbols() -> list[str]:
    site = Path(np.__file__).parent
    libs = [*site.rglob("*.so"), *(site.parent / "scipy" / "linalg").glob("*.so")]
    names: set[str] = set()
    for lib in libs:
        out = subprocess.run(
            ["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True
        ).stdout
        names |= {
            line.split()[-1]
            for line in out.splitlines()
            if line.split() and line.split()[-1].startswith("scipy_")
        }
    return sorted(n for n in names if "openblas" not in n and "@" not in n)


GUARDED = """
import ctypes
import numpy as np
ctypes.CDLL(None).rlnav_arm_blas_guard()
from rlnav.repro import goldens
print(goldens.compute({layers!r}))
print("products after:", {arm!r})
if {arm!r}:
    np.ones((3, 2)) @ np.ones((2, 4))  # must not get past here
"""


@pytest.mark.expensive
@pytest.mark.skipif(
    shutil.which("cc") is None or shutil.which("nm") is None, reason="needs a C compiler and nm"
)
def test_worlds_frames_labels_and_flights_call_no_blas(tmp_path: Path) -> None:
    """Every BLAS and LAPACK routine numpy (and scipy.linalg) can call is replaced, through
    LD_PRELOAD, by one that exits once armed (after numpy's import, whose own check of its BLAS
    is answered): generating worlds, rendering, labelling, flying, the expert and collecting a
    dataset still finish; a matrix product after them is caught."""
    symbols = _blas_symbols()
    assert any("dgemm" in s for s in symbols) and any("ddot" in s for s in symbols)
    src = tmp_path / "noblas.c"
    src.write_text(
        SHIM
        + "".join(
            f'void {s}(void) {{ blas_called("{s}"); }}\n'
            for s in symbols
            if s != "scipy_cblas_sdot64_"
        )
    )
    lib = tmp_path / "libnoblas.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O0", "-o", str(lib), str(src)], check=True)
    env = {**os.environ, "LD_PRELOAD": str(lib)}
    layers = NUMPY_LAYERS
    for arm in (False, True):
        proc = subprocess.run(
            [sys.executable, "-c", GUARDED.format(layers=layers, arm=arm)],
            env=env,
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=600,
        )
        if not arm:
            assert proc.returncode == 0, proc.stderr[-2000:]
            assert "products after: False" in proc.stdout
        else:
            assert proc.returncode == 97 and "BLAS routine called: scipy_cblas_dgemm" in (
                proc.stderr
            ), proc.stderr[-2000:]


# numpy's own names; features this CPU lacks are ignored by numpy, so each setting either
# restricts this machine or stands for a machine without those extensions
RESTRICTED = {
    "no AVX-512": "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR",
    "no AVX2, no FMA3": "AVX2 FMA3 AVX512F AVX512CD AVX512_SKX AVX512_ICL AVX512_SPR",
    "no AVX": "AVX F16C FMA3 AVX2 AVX512F AVX512CD AVX512_SKX AVX512_ICL AVX512_SPR",
    "baseline only": "SSSE3 SSE41 POPCNT SSE42 AVX F16C FMA3 AVX2 AVX512F AVX512CD AVX512_SKX",
}
CANARY = (
    "import hashlib, numpy as np; x = np.linspace(-9, 9, 4001, dtype=np.float32); "
    "print(hashlib.sha256(np.sin(x).tobytes() + np.exp(x / 3).tobytes()).hexdigest())"
)


def _run(code_or_module: list[str], disabled: str | None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("NPY_DISABLE_CPU_FEATURES", None)
    if disabled is not None:
        env["NPY_DISABLE_CPU_FEATURES"] = disabled
    return subprocess.run(
        [sys.executable, *code_or_module],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
        check=True,
    )


@pytest.mark.expensive
def test_digests_equal_the_committed_ones_under_restricted_dispatch() -> None:
    """Worlds, frames, labels, truth, flights, the agents and a dataset, computed in processes
    whose numpy may use fewer SIMD extensions, equal the committed goldens; a float32 sine in the
    same processes changes with the restriction (so the restriction took effect)."""
    golden = goldens.committed()
    native_canary = _run(["-c", CANARY], None).stdout
    changed = 0
    for name, disabled in RESTRICTED.items():
        found = json.loads(
            _run(
                ["-m", "rlnav.repro.goldens", "--layers", ",".join(NUMPY_LAYERS), "--json"],
                disabled,
            ).stdout
        )
        assert found == {k: golden[k] for k in NUMPY_LAYERS}, name
        changed += _run(["-c", CANARY], disabled).stdout != native_canary
    from numpy._core._multiarray_umath import __cpu_features__  # type: ignore[attr-defined]

    if __cpu_features__.get("AVX2"):
        assert changed >= 2  # "no AVX2" and below run other float32 sine loops here


def test_goldens_reproduce_here_world_layers() -> None:
    assert goldens.compute(NUMPY_LAYERS) == {k: goldens.committed()[k] for k in NUMPY_LAYERS}


@pytest.mark.expensive
def test_doctor_reproduces_and_names_a_differing_layer(tmp_path: Path) -> None:
    """``rlnav doctor`` checks every layer (training in the reproducible mode it sets up) and
    exits 0 here; against a record with one digest changed it exits 1 and names that layer."""

    def doctor(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "rlnav.cli", "doctor", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=600,
        )

    record = tmp_path / "here.json"
    ok = doctor("--json", str(record))
    assert ok.returncode == 0, ok.stdout[-3000:] + ok.stderr[-3000:]
    assert "all 12 layers reproduce" in ok.stdout and "OpenBLAS kernel" in ok.stdout
    assert "30 functions replaced; kept: vmdErfInv vmsErfInv" in ok.stdout
    written = json.loads(record.read_text())
    assert written["digests"] == goldens.committed() and written["differ"] == []
    written["digests"]["labels"] = "0" * 64
    other = tmp_path / "other.json"
    other.write_text(json.dumps(written))
    bad = doctor("--layers", "labels,flights", "--against", str(other))
    assert bad.returncode == 1 and "1 of 2 layers differ" in bad.stdout and "(labels;" in bad.stdout
    garbage = tmp_path / "garbage.json"
    garbage.write_text("[1, 2]")
    user = doctor("--against", str(garbage))
    assert user.returncode == 2 and "garbage.json: key 'digests'" in user.stderr
    assert "Traceback" not in user.stderr


def test_content_hash_sees_one_pixel_the_file_sizes_do_not(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from rich.console import Console

    from rlnav.data.collect import CollectConfig, collect
    from rlnav.data.format import DatasetError, FrameDataset

    root = tmp_path / "ds"
    collect(CollectConfig("corridor", "train", 8, 0, frames_per_shard=4), root,
            console=Console(quiet=True))  # fmt: skip
    before = FrameDataset.open(root)
    assert before.verify() == 2  # both shards carry the digest written with them
    content, recorded = before.content_hash(), before.digest()
    rgb = root / "shard-00001" / "rgb.npy"
    arr = np.load(rgb)
    arr[0, 0, 0, 0] ^= 1
    np.save(rgb, arr)
    after = FrameDataset.open(root)
    assert after.content_hash() != content
    assert after.digest() == recorded  # the recorded identity, cheap: verify says it is stale
    with pytest.raises(DatasetError, match=r"shard-00001: its arrays differ from the digest"):
        after.verify()
    from rlnav.cli import main

    assert main(["data", "verify", str(root)]) == 2
    assert "shard-00001: its arrays differ" in capsys.readouterr().err
    arr[0, 0, 0, 0] ^= 1
    np.save(rgb, arr)
    assert FrameDataset.open(root).content_hash() == content
    assert FrameDataset.open(root).verify() == 2
    assert main(["data", "verify", str(root)]) == 0
    said = " ".join(capsys.readouterr().out.split())  # rich wraps at the terminal's width
    assert "2 of 2 shards hold what was written at collection" in said
    elsewhere = tmp_path / "sha256"  # a digest that points elsewhere is refused, not skipped
    elsewhere.write_text((root / "shard-00000" / "sha256").read_text())
    (root / "shard-00000" / "sha256").unlink()
    (root / "shard-00000" / "sha256").symlink_to(elsewhere)
    with pytest.raises(DatasetError, match=r"shard-00000/sha256: a symbolic link"):
        FrameDataset.open(root).verify()
    # a dataset written before digests: nothing to compare, its identity digested from content
    for shard in ("shard-00000", "shard-00001"):
        (root / shard / "sha256").unlink()
    old = FrameDataset.open(root)
    assert old.verify() == 0 and old.digest() == recorded


def test_portable_math_replaces_every_mkl_vector_math_slot_and_restores_them() -> None:
    """Every MKL vector-math function libtorch_cpu links to is replaced inside the block (but the
    documented ``UNREPLACED``), the slots the ELF parser finds hold, before, the addresses the
    dynamic linker gives those symbols (so they are the right slots), and on exit they point
    back at MKL (nested blocks too)."""
    import ctypes

    from rlnav.core import portable_math as pm

    path = pm.libtorch_cpu_path()
    slots = pm.jump_slots(path)
    assert {"vmsSqrt", "vmsExp", "vmsLn", "vmsTanh", "vmdExp"} <= set(slots)
    lib = ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_NOW)
    base = pm._load_base(path)
    for name, offset in slots.items():
        target = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
        assert ctypes.c_uint64.from_address(base + offset).value == target, name
    assert not any(pm.replaced_slots().values())
    with pm.portable_math():
        with pm.portable_math():
            inner = pm.replaced_slots()
        still = pm.replaced_slots()
    assert {k for k, v in inner.items() if not v} == set(pm.UNREPLACED) & set(slots)
    assert still == inner
    assert not any(pm.replaced_slots().values())


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_portable_math_gives_ieee_roots_and_the_c_librarys_functions(dtype: str) -> None:
    """Inside the block torch's sqrt is IEEE's (MKL's is not, for float32 here: 20% differ in
    the last bit) and exp, log, tanh, sin, cos, tan, arc functions, erf, erfc, log2 and log10 are
    the C library's double-precision results rounded once, in place too, over a tensor ATen's
    two threads split (its grain is 2,048 elements); logsumexp, which calls MKL's exp from
    inside ATen, follows; gradients flow; torch_settings' reproducible mode turns it on unless
    RLNAV_PORTABLE_MATH=0."""
    import math

    import torch

    from rlnav.core.portable_math import portable_math
    from rlnav.core.torch_setup import torch_settings

    torch.set_num_threads(2)
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(6_000, generator=g, dtype=torch.float64) * 0.98 + 0.01).to(
        getattr(torch, dtype)
    )
    exact = torch.from_numpy(np.sqrt(x.numpy()))
    names = [
        "exp",
        "log",
        "tanh",
        "sin",
        "cos",
        "tan",
        "acos",
        "asin",
        "atan",
        "erf",
        "erfc",
        "log2",
        "log10",
    ]
    with portable_math():
        got = x.sqrt()
        y = x.clone()
        y.exp_()
        funcs = {name: getattr(torch, name)(x) for name in names}
        m = x.reshape(60, 100)
        lse = torch.logsumexp(m, 1)
        w = x[:10].clone().requires_grad_()
        w.sqrt().sum().backward()
    assert torch.equal(got, exact)
    assert torch.equal(w.grad, 0.5 / exact[:10])
    for name, value in funcs.items():
        fn = getattr(math, name)
        ref = np.array([fn(v) for v in x.double().tolist()]).astype(dtype)
        assert np.array_equal(value.numpy(), ref), name
    assert torch.equal(y, funcs["exp"])
    mx = m.amax(1, keepdim=True)
    e = torch.tensor([math.exp(v) for v in (m - mx).double().flatten().tolist()], dtype=x.dtype)
    s = e.reshape(60, 100).sum(1)
    ref_lse = torch.tensor([math.log(v) for v in s.double().tolist()], dtype=x.dtype)
    assert torch.equal(lse, ref_lse + mx.squeeze(1))
    outside = x.sqrt()
    if dtype == "float32":
        assert (outside != exact).float().mean() > 0.01  # MKL's roots
    with torch_settings(1, reproducible=True) as prov:
        assert prov["portable_math"] and torch.equal(x.sqrt(), exact)
    with torch_settings(1, reproducible=True, portable_math=False) as prov:
        assert not prov["portable_math"] and torch.equal(x.sqrt(), outside)
    with torch_settings(1, reproducible=False) as prov:
        assert not prov["portable_math"] and torch.equal(x.sqrt(), outside)


def test_resume_refuses_a_run_trained_with_the_other_vector_math(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A reproducible run trained with MKL's vector math (or recorded before the flag existed)
    is not continued by a process that uses rlnav.core.portable_math, nor the other way round: its
    weights would mix the two; with the same math it is "already finished"."""
    from rlnav.runs.schema import RunError, base_record, finished_before

    recipe = {"reproducible": True, "epochs": 2}
    run = tmp_path / "run"
    run.mkdir()

    def write(machine: dict) -> None:
        record = base_record("supervised", "two-stage", 0, recipe, machine, "test", {})
        record["finished"] = True
        (run / "config.json").write_text(json.dumps(record))

    monkeypatch.delenv("RLNAV_PORTABLE_MATH", raising=False)
    for old_machine in ({"portable_math": False}, {}):
        write(old_machine)
        with pytest.raises(RunError, match="set RLNAV_PORTABLE_MATH=0"):
            finished_before(run, "supervised", "two-stage", 0, recipe, resume=True)
    monkeypatch.setenv("RLNAV_PORTABLE_MATH", "0")
    assert finished_before(run, "supervised", "two-stage", 0, recipe, resume=True)
    write({"portable_math": True})
    with pytest.raises(RunError, match="unset RLNAV_PORTABLE_MATH"):
        finished_before(run, "supervised", "two-stage", 0, recipe, resume=True)
    monkeypatch.delenv("RLNAV_PORTABLE_MATH")
    assert finished_before(run, "supervised", "two-stage", 0, recipe, resume=True)
    fast = {"reproducible": False, "epochs": 2}
    record = json.loads((run / "config.json").read_text())
    record["recipe"] = fast
    (run / "config.json").write_text(json.dumps(record))
    monkeypatch.setenv("RLNAV_PORTABLE_MATH", "0")
    assert finished_before(run, "supervised", "two-stage", 0, fast, resume=True)
