"""Hostile inputs to the RGB-D importers (property-based, hypothesis): random frames and
intrinsics, random and truncated image files, random and truncated .mat files end in a dataset
that reads back valid or in a one-line error, never a traceback or a silently wrong dataset."""

import math

import cv2
import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from rich.console import Console

from rlnav.cli import main
from rlnav.data.format import FrameDataset
from rlnav.data.labels import Intrinsics
from rlnav.data.rgbd import RGBDImportError, import_rgbd
from tests.reliability import tally

QUIET = Console(quiet=True)
SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
hostile_floats = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False, width=32)
metres = st.floats(
    0.75, 8.0, width=32, allow_subnormal=False
)  # inside the importer's plausible medians
depth_values = st.one_of(metres, hostile_floats)  # the pixels drawn apart from the fill


@st.composite
def frame_sets(draw):
    """1-3 frames of one random size (1..48 x 1..64): random colour, depth mostly plausible
    with NaN, infinities, negatives, zeros and huge values mixed in; and a dataset size, most
    often one the frames can give (they are never enlarged)."""
    h, w = draw(st.integers(1, 48)), draw(st.integers(1, 64))
    n = draw(st.integers(1, 3))
    rgb = draw(hnp.arrays(np.uint8, (n, h, w, 3)))
    depth = draw(hnp.arrays(np.float32, (n, h, w), elements=depth_values, fill=metres))
    fits = st.tuples(st.integers(1, max(1, h // 2)), st.integers(1, max(1, w // 2)))
    size = draw(st.one_of(fits, fits, fits, st.tuples(st.integers(1, 80), st.integers(1, 96))))
    return [(rgb[i], depth[i], f"f{i}", {}) for i in range(n)], size


def mostly(fine: st.SearchStrategy, hostile: st.SearchStrategy = hostile_floats):
    """``fine`` seven times in eight, else ``hostile`` (not at 0: hypothesis favours it)."""
    return st.integers(0, 7).flatmap(lambda i: hostile if i == 5 else fine)


intrinsics = st.builds(
    Intrinsics,
    mostly(st.floats(20, 600, allow_subnormal=False)),
    mostly(st.floats(20, 600, allow_subnormal=False)),
    mostly(st.floats(0, 64, allow_subnormal=False)),
    mostly(st.floats(0, 48, allow_subnormal=False)),
)


def _valid(root) -> FrameDataset:
    """The dataset reads back through the checking reader, and every value is what it claims."""
    ds = FrameDataset.open(root)
    depth = ds.field("depth")
    assert np.isfinite(depth).all() and (depth >= 0).all()
    assert np.isfinite(ds.field("costs")).all()
    assert set(np.unique(ds.field("label"))) <= set(range(5))
    return ds


@SETTINGS
@given(frames_size=frame_sets(), k=intrinsics)
def test_random_frames_and_intrinsics_import_valid_or_are_one_clear_error(
    tmp_path_factory, frames_size, k
) -> None:
    frames, size = frames_size
    out = tmp_path_factory.mktemp("imp") / "ds"
    tally("inputs", "RGB-D frames, intrinsics, sizes (random, NaN, inf)", "tried")
    try:
        import_rgbd(len(frames), iter(frames), k, out, source="prop", size=size, console=QUIET)
    except RGBDImportError as exc:
        assert "\n" not in str(exc)
        assert not out.exists()  # nothing half-written
        tally("inputs", "RGB-D frames, intrinsics, sizes (random, NaN, inf)", "refused")
        return
    ds = _valid(out)
    assert len(ds) == len(frames)
    assert ds.field("depth").shape[1:] == size
    finite_k = all(math.isfinite(v) for v in (k.fx, k.fy, k.cx, k.cy)) and k.fx > 0 and k.fy > 0
    assert finite_k  # an import with unusable intrinsics must have been refused
    tally("inputs", "RGB-D frames, intrinsics, sizes (random, NaN, inf)", "accepted")


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


GOOD_RGB = np.full((24, 32, 3), 120, np.uint8)
GOOD_DEPTH = np.full((24, 32), 2.0 * 5000, np.uint16)  # 2 m at TUM's 5000 per metre


def _variants(good: bytes) -> st.SearchStrategy[bytes]:
    """A file as an importer may meet it: whole, truncated, random bytes, empty, or another
    kind of image (8-bit depth, 16-bit or 4-channel colour, other size)."""
    return st.one_of(
        st.just(good),
        st.integers(0, len(good) - 1).map(lambda n: good[:n]),
        st.binary(max_size=256),
        st.sampled_from(
            [
                _png(GOOD_RGB[..., 0]),
                _png(GOOD_DEPTH.astype(np.uint8)),
                _png(np.dstack([GOOD_RGB, GOOD_RGB[..., :1]])),
                _png(np.dstack([GOOD_DEPTH] * 3)),
                _png(GOOD_DEPTH[:12]),
                _png(np.zeros_like(GOOD_DEPTH)),
            ]
        ),
    )


def _one_line_or_dataset(args, out, capsys, case: str) -> None:
    tally("inputs", case, "tried")
    code = main(args)  # a traceback would be raised here and fail the test
    err = capsys.readouterr().err.strip().splitlines()
    if code == 0:
        _valid(out)
        tally("inputs", case, "accepted")
    else:
        assert code == 2 and len(err) == 1 and err[0].startswith("rlnav: error:"), err
        assert not out.exists()
        tally("inputs", case, "refused")


@SETTINGS
@given(rgb=_variants(_png(GOOD_RGB[..., ::-1])), depth=_variants(_png(GOOD_DEPTH)))
def test_random_and_truncated_image_files_import_valid_or_are_one_line(
    tmp_path_factory, capsys, rgb, depth
) -> None:
    root = tmp_path_factory.mktemp("folder")
    for sub, data in (("rgb", rgb), ("depth", depth)):
        (root / sub).mkdir()
        (root / sub / "000.png").write_bytes(data)
    out = root / "ds"
    intr = ["--fx", "30", "--fy", "30", "--cx", "16", "--cy", "12"]
    args = ["data", "import-rgbd", "folder", str(root), *intr, "--size", "12x16", "--out", str(out)]
    _one_line_or_dataset(args, out, capsys, "RGB-D image files (random, truncated, other kinds)")


def _mat_bytes(tmp_path, images: np.ndarray, depths: np.ndarray) -> bytes:
    path = tmp_path / "src.mat"
    with h5py.File(path, "w") as f:
        f.create_dataset("images", data=images)
        f.create_dataset("depths", data=depths)
    return path.read_bytes()


@pytest.fixture(scope="module")
def good_mat(tmp_path_factory) -> bytes:
    """A small .mat in NYUv2's layout: 2 frames of 24x32, 2 m away (MATLAB's axes reversed)."""
    images = np.full((2, 3, 32, 24), 100, np.uint8)
    return _mat_bytes(tmp_path_factory.mktemp("mat"), images, np.full((2, 32, 24), 2.0))


@SETTINGS
@given(data=st.data())
def test_random_and_truncated_mat_files_import_valid_or_are_one_line(
    tmp_path_factory, capsys, good_mat, data
) -> None:
    root = tmp_path_factory.mktemp("nyu")
    kind = data.draw(st.sampled_from(["whole", "truncated", "truncated", "random", "other arrays"]))
    if kind == "whole":
        content = good_mat
    elif kind == "truncated":
        content = good_mat[: data.draw(st.integers(0, len(good_mat) - 1))]
    elif kind == "random":
        content = data.draw(st.binary(max_size=2048))
    else:  # wrong shapes, dtypes and values where NYUv2 has its two arrays
        images = data.draw(
            hnp.arrays(
                st.sampled_from([np.uint8, np.float32, np.int64]),
                hnp.array_shapes(min_dims=1, max_dims=4, max_side=6),
                elements=st.integers(0, 255),
            )
        )
        depths = data.draw(
            hnp.arrays(
                np.float32,
                hnp.array_shapes(min_dims=1, max_dims=3, max_side=6),
                elements=depth_values,
            )
        )
        content = _mat_bytes(root, images, depths)
    (root / "nyu.mat").write_bytes(content)
    out = root / "ds"
    args = [
        "data",
        "import-rgbd",
        "nyu",
        str(root / "nyu.mat"),
        "--size",
        "12x16",
        "--out",
        str(out),
    ]
    _one_line_or_dataset(args, out, capsys, ".mat files (random, truncated, other arrays)")
