import subprocess
import sys

import cv2
import h5py
import numpy as np
import pytest
from rich.console import Console

from rlnav.data.format import FrameDataset
from rlnav.data.labels import Intrinsics, Labeller
from rlnav.data.rgbd import (
    NYU_INTRINSICS,
    RGBDImportError,
    crop_resize,
    import_rgbd,
    normals_from_depth,
    read_nyu_mat,
    read_rgbd_folder,
)
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.world import generate_world, load_family

from .conftest import free_poses

QUIET = Console(quiet=True)
NYU_SPEC = CameraSpec(height=480, width=640, hfov_deg=2 * np.degrees(np.arctan(320 / 518.86)))


@pytest.fixture(scope="module")
def frames():
    """Three rendered 480x640 RGB-D frames standing in for a real camera's."""
    world = generate_world(load_family("office"), 1)
    cam, scene = Camera(NYU_SPEC), Scene(world)
    out = []
    for pose in free_poses(world, 3, np.random.default_rng(0)):
        f = cam.render(scene, pose)
        out.append((f.rgb.copy(), f.depth.copy(), f.normal.copy()))
    return out


def write_nyu(path, frames, depths_shape=None) -> None:
    """A .mat (HDF5, MATLAB v7.3) with NYUv2's layout: axes reversed as MATLAB stores them."""
    images = np.stack([rgb.transpose(2, 1, 0) for rgb, _, _ in frames])  # (N, 3, W, H)
    depths = np.stack([d.T for _, d, _ in frames])  # (N, W, H)
    if depths_shape is not None:
        depths = np.zeros(depths_shape, np.float32)
    with h5py.File(path, "w") as f:
        f.create_dataset("images", data=images)
        f.create_dataset("depths", data=depths)


def test_nyu_mat_round_trip(frames, tmp_path) -> None:
    mat = tmp_path / "nyu.mat"
    write_nyu(mat, frames)
    n, it = read_nyu_mat(mat)
    got = list(it)
    assert n == 3
    for (rgb, depth, _), (g_rgb, g_depth, *_) in zip(frames, got, strict=True):
        np.testing.assert_array_equal(g_rgb, rgb)  # MATLAB's axes undone
        np.testing.assert_array_equal(g_depth, depth)
    n, it = read_nyu_mat(mat)
    out = import_rgbd(n, it, NYU_INTRINSICS, tmp_path / "ds", source="nyu", console=QUIET)
    ds = FrameDataset.open(out)
    assert len(ds) == 3 and ds.meta["safe_source"] == "point_cloud"
    k = ds.meta["intrinsics"]
    labeller = Labeller(Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"]))
    np.testing.assert_array_equal(labeller(ds.field("depth")).label, ds.field("label"))
    rgb0, depth0, _ = crop_resize(frames[0][0], frames[0][1], NYU_INTRINSICS, (64, 80))
    np.testing.assert_array_equal(ds[0]["rgb"], rgb0)
    np.testing.assert_array_equal(ds[0]["depth"], depth0)


def test_crop_resize_keeps_the_pixel_rays(frames) -> None:
    """A 3-D point projects to the same place before and after crop + resize."""
    k = Intrinsics.from_matrix(NYU_SPEC.intrinsics)
    _, depth, _ = frames[0]
    _, small, k2 = crop_resize(frames[0][0], depth, k, (64, 80))
    assert small.shape == (64, 80)
    assert k2.fx == pytest.approx(k2.fy, rel=1e-3)  # square pixels kept
    v, u = 40, 50  # a pixel of the small image; its centre in the big one:
    big_u = (u + 0.5 - k2.cx) / k2.fx * k.fx + k.cx - 0.5
    big_v = (v + 0.5 - k2.cy) / k2.fy * k.fy + k.cy - 0.5
    assert small[v, u] == pytest.approx(depth[round(big_v), round(big_u)], rel=0.05)


def test_normals_from_plane_fits_match_true_normals(frames) -> None:
    k = Intrinsics.from_matrix(NYU_SPEC.intrinsics)
    for _, depth, true_normal in frames:
        est = normals_from_depth(depth, k)
        valid = np.linalg.norm(est, axis=-1) > 0.5
        cos = np.clip((est * true_normal).sum(-1)[valid], -1, 1)
        angle = np.degrees(np.arccos(cos))
        assert np.median(angle) < 1.0
        assert np.percentile(angle, 90) < 5.0  # only pixels at depth edges mix two planes


def test_tum_folder_import(frames, tmp_path) -> None:
    folder = tmp_path / "tum"
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    for i, (rgb, depth, _) in enumerate(frames):
        cv2.imwrite(str(folder / "rgb" / f"{i:04d}.png"), rgb[..., ::-1])
        cv2.imwrite(
            str(folder / "depth" / f"{i:04d}.png"), np.round(depth * 5000).astype(np.uint16)
        )
    n, it = read_rgbd_folder(folder, 5000.0)
    got = list(it)
    np.testing.assert_array_equal(got[1][0], frames[1][0])
    np.testing.assert_allclose(got[1][1], frames[1][1], atol=1.0 / 5000)
    k = Intrinsics.from_matrix(NYU_SPEC.intrinsics)
    n, it = read_rgbd_folder(folder, 5000.0)
    ds = FrameDataset.open(import_rgbd(n, it, k, tmp_path / "ds", source="tum", console=QUIET))
    assert len(ds) == 3


def _existing(tmp_path, frames):
    """An existing dataset that a failed import must leave as it was."""
    mat = tmp_path / "ok.mat"
    write_nyu(mat, frames[:1])
    n, it = read_nyu_mat(mat)
    out = import_rgbd(n, it, NYU_INTRINSICS, tmp_path / "ds", source="nyu", console=QUIET)
    return out, {p.name: p.stat().st_mtime_ns for p in out.rglob("*")}


def test_truncated_mat_is_a_clear_error_and_keeps_the_dataset(frames, tmp_path) -> None:
    out, before = _existing(tmp_path, frames)
    mat = tmp_path / "cut.mat"
    write_nyu(mat, frames)
    data = mat.read_bytes()
    mat.write_bytes(data[: len(data) // 2])
    with pytest.raises(RGBDImportError, match=r"cut\.mat"):
        n, it = read_nyu_mat(mat)
        import_rgbd(n, it, NYU_INTRINSICS, out, source="nyu", overwrite=True, console=QUIET)
    assert {p.name: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    assert not list(tmp_path.glob(".ds.*"))  # no temporary left behind


def test_wrong_shapes_are_a_clear_error(frames, tmp_path) -> None:
    mat = tmp_path / "bad.mat"
    write_nyu(mat, frames, depths_shape=(3, 480, 640))  # not MATLAB's reversed axes
    with pytest.raises(RGBDImportError, match=r"wrong shapes.*'depths' \(3, 480, 640\)"):
        read_nyu_mat(mat)
    with h5py.File(tmp_path / "nokey.mat", "w") as f:
        f.create_dataset("rgb", data=np.zeros((1, 3, 4, 4), np.uint8))
    with pytest.raises(RGBDImportError, match="key 'images' missing"):
        read_nyu_mat(tmp_path / "nokey.mat")


def test_bad_folder_inputs(frames, tmp_path) -> None:
    folder = tmp_path / "f"
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    cv2.imwrite(str(folder / "rgb" / "0.png"), frames[0][0])
    cv2.imwrite(str(folder / "depth" / "0.png"), (frames[0][1] * 10).astype(np.uint8))
    _, it = read_rgbd_folder(folder, 5000.0)
    with pytest.raises(RGBDImportError, match="16-bit depth PNG or PGM, got uint8"):
        list(it)
    cv2.imwrite(str(folder / "rgb" / "1.png"), frames[0][0])
    with pytest.raises(RGBDImportError, match="1 of 2 colour and 1 depth images have no partner"):
        read_rgbd_folder(folder, 5000.0)


def test_cli_import_error_is_one_line(tmp_path) -> None:
    bad = tmp_path / "x.mat"
    bad.write_bytes(b"not hdf5 at all")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rlnav.cli",
            "data",
            "import-rgbd",
            "nyu",
            str(bad),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "x.mat" in proc.stderr


def test_nyu_mat_with_float_colour_holding_nan_is_refused(frames, tmp_path) -> None:
    """Float colour was cast to uint8 (NaN became some byte) and imported, exit 0."""
    mat = tmp_path / "nyu.mat"
    bad = [(np.where(rgb > 128, np.nan, rgb.astype(np.float32)), d, x) for rgb, d, x in frames]
    write_nyu(mat, bad)
    n, it = read_nyu_mat(mat)
    with pytest.raises(RGBDImportError, match=r"nyu.mat: 'images' are float32; expected uint8"):
        import_rgbd(n, it, NYU_INTRINSICS, tmp_path / "ds", source="nyu", console=QUIET)
    assert not (tmp_path / "ds").exists()
