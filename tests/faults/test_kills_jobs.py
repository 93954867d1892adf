"""SIGKILL of the RGB-D import and of the main job (``rlnav compare``) at seeded random
moments: the next run ends with the uninterrupted run's artefacts, nothing half-written."""

import json

import cv2
import numpy as np
import pytest

from rlnav.data.format import FrameDataset
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.world import generate_world, load_family
from tests.conftest import free_poses

from .kill import kill_and_check, moments, rlnav, temporaries, timed

pytestmark = pytest.mark.expensive


def _tum_folder(root, n: int):
    """``n`` 120x160 RGB-D pairs (two rendered views, repeated) in the TUM folder layout."""
    world = generate_world(load_family("office"), 2)
    cam, scene = Camera(CameraSpec(height=120, width=160)), Scene(world)
    views = [cam.render(scene, p) for p in free_poses(world, 2, np.random.default_rng(1))]
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(n):
        f = views[i % 2]
        cv2.imwrite(str(root / "rgb" / f"{i:03d}.png"), f.rgb[..., ::-1])
        cv2.imwrite(
            str(root / "depth" / f"{i:03d}.png"), np.round(f.depth * 5000).astype(np.uint16)
        )
    return root


def test_import_killed_at_random_moments_keeps_the_old_dataset_or_the_new(tmp_path) -> None:
    folder = _tum_folder(tmp_path / "src", 80)

    def args(size: str, out) -> tuple[str, ...]:
        intrinsics = ("--fx", "200", "--fy", "200", "--cx", "80", "--cy", "60")
        return (
            "data",
            "import-rgbd",
            "folder",
            str(folder),
            *intrinsics,
            "--size",
            size,
            "--out",
            str(out),
            "--overwrite",
        )

    whole = timed(args("60x80", tmp_path / "whole"))
    new = FrameDataset.open(tmp_path / "whole").field("depth")
    out = tmp_path / "ds"
    assert rlnav(*args("30x40", out)).returncode == 0  # the dataset an --overwrite replaces
    old = FrameDataset.open(out).field("depth").copy()

    def old_or_new(out) -> None:  # between the two renames the old one waits beside --out
        where = out if out.exists() else out.with_name(f".{out.name}.old")
        depth = FrameDataset.open(where).field("depth")
        assert any(d.shape == depth.shape and np.array_equal(d, depth) for d in (old, new))

    # within the import's own time: on a fast machine it finished before 2 s and no kill landed
    # (the reliability table then lost the case)
    for after in moments(4, min(2.0, 0.4 * whole), 0.9 * whole, 3):
        case = "SIGKILL of rlnav data import-rgbd --overwrite"
        kill_and_check(case, args("60x80", out), out, after, old_or_new)
    assert rlnav(*args("60x80", out)).returncode == 0
    assert np.array_equal(FrameDataset.open(out).field("depth"), new)
    assert temporaries(tmp_path) == [] and not (tmp_path / ".ds.old").exists()


COMPARE = (
    "compare",
    "--episodes",
    "1",
    "--supervised-frames",
    "64",
    "--supervised-epochs",
    "1",
    "--seeds",
    "1",
)


def _episodes(out) -> list[dict]:
    """The closed-loop episodes, without the wall-clock latencies (they differ run to run)."""
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if not k.startswith("latenc")} for r in rows]


def test_the_main_job_killed_at_a_random_moment_reruns_to_the_same_results(tmp_path) -> None:
    """The main job at a tiny budget (gallery, supervised training, closed loop), once
    uninterrupted, then in another folder killed and run again (``rlnav compare`` resumes its
    dataset and trainings and redoes the closed loop)."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    took = timed((*COMPARE, "--out", "out"), cwd=whole)  # its data/ and runs/ go there
    summary = json.loads((whole / "out" / "summary.json").read_text())["summary"]
    assert {(r["family"], r["policy"]) for r in summary} >= {
        ("corridor", "random"),
        ("office", "straight"),
        ("clutter", "expert"),
        ("clutter", "supervised two-stage"),
        ("mixed", "supervised direct-rgb"),
    }
    keys = {(r["algo"], r["backbone"], r["fusion"], tuple(r["train_seeds"])) for r in summary}
    assert ("supervised", "two-stage", "none", (0,)) in keys
    for r in summary:  # [estimate, low, high]
        low, high = r["route_progress"][1:]
        assert 0.0 <= low <= r["route_progress"][0] <= high <= 1.0
    for name in ("gallery.png", "closed_loop.png", "summary.md", "trajectories.png"):
        assert (whole / "out" / name).stat().st_size > 0

    for after in moments(6, 5.0, took, 1):
        kill_and_check(
            "SIGKILL of the main job (rlnav compare)",
            (*COMPARE, "--out", "out"),
            cut,
            after,
            cwd=cut,
        )
    assert rlnav(*COMPARE, "--out", "out", cwd=cut).returncode == 0
    assert _episodes(cut / "out") == _episodes(whole / "out")
    for run in sorted((whole / "runs" / "quickstart").iterdir()):
        twin = cut / "runs" / "quickstart" / run.name
        assert (twin / "model.safetensors").read_bytes() == (run / "model.safetensors").read_bytes()
    assert temporaries(cut) == []
