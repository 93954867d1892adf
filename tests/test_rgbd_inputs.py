"""The RGB-D importer on the inputs real datasets give it: pairing, scales, layouts, faults."""

import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from rich.console import Console

from rlnav.data.format import FrameDataset, shard_name
from rlnav.data.labels import Intrinsics
from rlnav.data.rgbd import (
    FRAMES_PER_SHARD,
    RGBDImportError,
    check_depth,
    crop_resize,
    decode_depth,
    import_rgbd,
    read_7scenes,
    read_rgbd_folder,
)
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.world import generate_world, load_family
from tests.reliability import tally

from .conftest import free_poses

QUIET = Console(quiet=True)
K = Intrinsics(518.86 / 4, 519.47 / 4, 325.58 / 4, 253.74 / 4)  # NYU's, for the 120x160 frames


@pytest.fixture(scope="module")
def frames():
    spec = CameraSpec(height=120, width=160)
    world = generate_world(load_family("office"), 2)
    cam, scene = Camera(spec), Scene(world)
    out = []
    for pose in free_poses(world, 2, np.random.default_rng(1)):
        f = cam.render(scene, pose)
        out.append((f.rgb.copy(), f.depth.copy()))
    return out


def _folder(root, frames, names, depth_names=None, scale=5000.0, suffix=".png"):
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for (rgb, _), name in zip(frames, names, strict=False):
        cv2.imwrite(str(root / "rgb" / f"{name}.png"), rgb[..., ::-1])
    for (_, depth), name in zip(frames, depth_names or names, strict=False):
        raw = np.round(depth * scale).astype(np.uint16)
        cv2.imwrite(str(root / "depth" / f"{name}{suffix}"), raw)
    return root


def _cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "rlnav.cli", "data", "import-rgbd", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )


def test_overwrite_refuses_a_folder_that_is_not_a_dataset(frames, tmp_path) -> None:
    folder = _folder(tmp_path / "src", frames, ["a", "b"])
    mine = tmp_path / "my_files"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    n, it = read_rgbd_folder(folder, 5000.0)
    with pytest.raises(RGBDImportError, match="replaces only an rlnav dataset"):
        import_rgbd(n, it, K, mine, source="tum", overwrite=True, console=QUIET)
    assert (mine / "thesis.tex").read_text() == "years of work"
    n, it = read_rgbd_folder(folder, 5000.0)
    first = import_rgbd(n, it, K, tmp_path / "ds", source="tum", console=QUIET)
    n, it = read_rgbd_folder(folder, 5000.0)
    import_rgbd(n, it, K, first, source="tum", overwrite=True, console=QUIET)  # a dataset: ok
    assert len(FrameDataset.open(first)) == 2


@pytest.mark.parametrize(
    ("written", "read", "message"),
    [
        (5000.0, 1.0, r"median depth .* m with --depth-scale 1; --depth-scale 5000 would give"),
        (1000.0, 5000.0, r"with --depth-scale 5000; --depth-scale 1000 would give"),
    ],
)
def test_implausible_depth_names_the_likely_scale(frames, tmp_path, written, read, message):
    folder = _folder(tmp_path / "src", frames, ["a", "b"], scale=written)
    n, it = read_rgbd_folder(folder, read)
    with pytest.raises(RGBDImportError, match=message):
        import_rgbd(n, it, K, tmp_path / "ds", source="tum", depth_scale=read, console=QUIET)
    assert not (tmp_path / "ds").exists() and not list(tmp_path.glob(".ds.*"))


def test_all_zero_depth_is_refused() -> None:
    with pytest.raises(RGBDImportError, match=r"only 0.0% of the pixels have depth"):
        check_depth(np.zeros((48, 64), np.float32), "zero.png", 5000.0)
    with pytest.raises(RGBDImportError, match="have depth"):
        check_depth(np.full((48, 64), np.nan, np.float32), "nan.png")


def test_pairs_by_name_not_by_order(frames, tmp_path) -> None:
    folder = _folder(tmp_path / "src", frames, ["a", "b"], depth_names=["b", "c"])
    with pytest.raises(RGBDImportError, match=r"2 of 2 colour and 2 depth.*a\.png, c\.png"):
        read_rgbd_folder(folder, 5000.0)
    good = _folder(tmp_path / "good", frames, ["b", "a"])  # names written in another order
    _, it = read_rgbd_folder(good, 5000.0)
    got = list(it)
    assert [g[2] for g in got] == ["a.png", "b.png"]
    np.testing.assert_array_equal(got[0][0], frames[1][0])  # a.png is frames[1]


def test_tum_timestamps_pair_by_nearest_time(frames, tmp_path) -> None:
    folder = _folder(
        tmp_path / "tum",
        frames,
        ["1305031102.175304", "1305031102.211214"],
        depth_names=["1305031102.160407", "1305031102.226738"],
    )
    _, it = read_rgbd_folder(folder, 5000.0)
    got = list(it)
    assert [sorted(g[3]) for g in got] == [
        ["depth/1305031102.160407.png", "rgb/1305031102.175304.png"],
        ["depth/1305031102.226738.png", "rgb/1305031102.211214.png"],
    ]
    far = _folder(tmp_path / "far", frames, ["10.0", "20.0"], depth_names=["10.01", "20.5"])
    with pytest.raises(RGBDImportError, match=r"at most 0.02 s apart.*20.0.png, 20.5.png"):
        read_rgbd_folder(far, 5000.0)


def test_16_bit_pgm_depth(frames, tmp_path) -> None:
    folder = _folder(tmp_path / "pgm", frames, ["0", "1"], suffix=".pgm")
    _, it = read_rgbd_folder(folder, 5000.0)
    got = list(it)
    np.testing.assert_allclose(got[1][1], frames[1][1], atol=1.0 / 5000)


def test_sun_rgbd_bit_rotated_depth_decodes_to_metres(frames) -> None:
    mm = np.round(frames[0][1] * 1000).astype(np.uint16)
    stored = ((mm << 3) | (mm >> 13)).astype(np.uint16)  # as SUN RGB-D writes it
    np.testing.assert_allclose(decode_depth(stored, 1000.0, "sunrgbd"), mm / 1000.0, atol=1e-6)
    assert not np.allclose(decode_depth(stored, 1000.0), mm / 1000.0)


def test_seven_scenes_layout(frames, tmp_path) -> None:
    seq = tmp_path / "chess" / "seq-01"
    seq.mkdir(parents=True)
    for i, (rgb, depth) in enumerate(frames):
        cv2.imwrite(str(seq / f"frame-{i:06d}.color.png"), rgb[..., ::-1])
        raw = np.round(depth * 1000).astype(np.uint16)
        raw[0, :10] = 65535  # 7-Scenes' unknown depth
        cv2.imwrite(str(seq / f"frame-{i:06d}.depth.png"), raw)
    n, it = read_7scenes(tmp_path / "chess")
    got = list(it)
    assert n == 2 and (got[0][1][0, :10] == 0).all()
    np.testing.assert_allclose(got[1][1][5:], frames[1][1][5:], atol=1e-3)
    (seq / "frame-000001.depth.png").unlink()
    with pytest.raises(RGBDImportError, match="lack their colour or depth image"):
        read_7scenes(tmp_path / "chess")


def test_meta_records_scale_encoding_split_and_source_hashes(frames, tmp_path) -> None:
    import hashlib

    folder = _folder(tmp_path / "src", frames, ["a", "b"])
    proc = _cli(
        "folder",
        folder,
        "--out",
        tmp_path / "ds",
        *["--fx", "200", "--fy", "200", "--cx", "80", "--cy", "60"],
    )
    assert proc.returncode == 0, proc.stderr
    meta = json.loads((tmp_path / "ds" / "meta.json").read_text())
    assert meta["depth_scale"] == 5000.0 and meta["depth_encoding"] == "plain"
    assert meta["split"] == "test"
    for name in ("rgb/a.png", "depth/a.png", "rgb/b.png", "depth/b.png"):
        digest = hashlib.sha256((folder / name).read_bytes()).hexdigest()
        assert meta["source_files"][name] == digest
    assert len(meta["source_files"]) == 4


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nyu", "x.mat", "--fx", "500"], "--fx cannot be used"),
        (["nyu", "x.mat", "--depth-scale", "1000"], "--depth-scale cannot be used"),
        (
            ["folder", "src", *["--fx", "-500", "--fy", "500", "--cx", "1", "--cy", "1"]],
            "--fx -500.0: must be positive",
        ),
        (
            ["folder", "src", *["--fx", "0", "--fy", "500", "--cx", "1", "--cy", "1"]],
            "--fx 0.0: must be positive",
        ),
    ],
)
def test_cli_refuses_settings_it_would_ignore_or_misuse(frames, tmp_path, args, message) -> None:
    _folder(tmp_path / "src", frames, ["a"])
    (tmp_path / "x.mat").write_bytes(b"")
    proc = _cli(*args, "--out", tmp_path / "ds", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_help_shows_every_default() -> None:
    proc = _cli("--help")
    text = " ".join(proc.stdout.split())
    for default in (
        "(default: 64x80)",
        "(default: authors)",
        "(default: test)",
        "(default: plain)",
    ):
        assert default in text
    assert "(default: None)" not in text


@pytest.mark.expensive
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_killed_import_leaves_no_temporary_and_no_traceback(frames, tmp_path, sig) -> None:
    # Killed once its first shard is written, with two shards of frames still to come: a kill
    # timed by the clock landed after the import had finished on a fast CPU (exit -2 in CI).
    n = 2 * FRAMES_PER_SHARD + 64
    folder = _folder(tmp_path / "src", frames * (n // 2), [f"{i:04d}" for i in range(n)])
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rlnav.cli",
            "data",
            "import-rgbd",
            "folder",
            str(folder),
            "--out",
            str(tmp_path / "ds"),
            "--size",
            "120x160",
            *["--fx", "200", "--fy", "200", "--cx", "80", "--cy", "60"],
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        # A shell's background job starts with SIGINT ignored, and Python then installs no
        # KeyboardInterrupt handler: give the child the default, as a terminal would.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while not list(tmp_path.glob(f".ds.*.rlnav-tmp/{shard_name(0)}")):
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.02)
    os.kill(proc.pid, sig)
    tally("faults", "SIGTERM or Ctrl-C of rlnav data import-rgbd", "injected")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err and "interrupted" in err
    assert not list(tmp_path.glob(".ds*")) and not (tmp_path / "ds").exists()
    tally("faults", "SIGTERM or Ctrl-C of rlnav data import-rgbd", "survived")


def test_resize_samples_the_centre_of_each_block() -> None:
    depth = np.tile(np.arange(640, dtype=np.float32), (480, 1)) + 1.0  # value = column + 1
    rgb = np.zeros((480, 640, 3), np.uint8)
    _, small, k = crop_resize(rgb, depth, K, (60, 80))  # 8x8 blocks, no crop
    assert small[0, :3].tolist() == [5.0, 13.0, 21.0]  # columns 4, 12, 20: block centres
    assert k.cx == pytest.approx(K.cx / 8)


def test_a_kill_between_the_overwrite_renames_loses_no_dataset(frames, tmp_path) -> None:
    """Issue 11: a kill after the old dataset was moved aside and before the new one was in
    place left nothing at --out; the next import puts the old one back first."""
    folder = _folder(tmp_path / "src", frames, ["a", "b"])
    n, it = read_rgbd_folder(folder, 5000.0)
    out = import_rgbd(n, it, K, tmp_path / "ds", source="tum", console=QUIET)
    before = FrameDataset.open(out).field("depth").copy()
    out.rename(tmp_path / ".ds.rlnav-old")  # the state the kill left
    n, it = read_rgbd_folder(folder, 5000.0)
    with pytest.raises(RGBDImportError, match="already exists"):
        import_rgbd(n, it, K, out, source="tum", console=QUIET)
    assert np.array_equal(FrameDataset.open(out).field("depth"), before)
    assert not (tmp_path / ".ds.rlnav-old").exists()


@pytest.mark.parametrize(
    ("k", "message"),
    [
        (Intrinsics(1e308, 1e308, 80.0, 60.0), r"fields of view 0 x 0 degrees"),
        (Intrinsics(130.0, 130.0, -1e6, 60.0), r"cx=-1000000.0, cy=60.0: the principal point"),
        (Intrinsics(0.5, 0.5, 80.0, 60.0), r"fields of view 179 x 179 degrees"),
    ],
)
def test_intrinsics_that_do_not_fit_the_frames_are_refused(frames, tmp_path, k, message) -> None:
    """fx 1e308 and cx -1e6 were accepted (finite, fx > 0) and labelled every frame."""
    folder = _folder(tmp_path / "src", frames, ["a", "b"])
    n, it = read_rgbd_folder(folder, 5000.0)
    tally("inputs", "intrinsics implausible for the frames (fov, principal point)", "tried")
    with pytest.raises(RGBDImportError, match=message):
        import_rgbd(n, it, k, tmp_path / "ds", source="tum", console=QUIET)
    assert not (tmp_path / "ds").exists()
    tally("inputs", "intrinsics implausible for the frames (fov, principal point)", "refused")
