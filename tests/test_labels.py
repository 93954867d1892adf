import numpy as np
import pytest
from scipy.spatial import cKDTree

from rlnav.data.label_check import COMPARISONS, label_agreement
from rlnav.data.labels import CostParams, Intrinsics, Labeller
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.sim.primitives import Primitive
from rlnav.world import generate_world, load_family

from .conftest import free_poses

SPEC = CameraSpec()
K = Intrinsics.from_matrix(SPEC.intrinsics)
H, W = SPEC.height, SPEC.width
VARIANTS = [CostParams.authors(), CostParams.paper()]


def plane_x(x: float, columns: slice) -> np.ndarray:
    """Depth of a vertical plane at camera x = ``x`` (m), seen in ``columns``; else unknown."""
    u = np.arange(W) + 0.5 - K.cx
    with np.errstate(divide="ignore"):
        z = x * K.fx / u
    depth = np.zeros((H, W))
    cols = np.zeros(W, bool)
    cols[columns] = True
    cols &= z > 0
    depth[:, cols] = z[cols]
    return depth


def test_wall_straight_ahead_makes_straight_the_costliest() -> None:
    labels = Labeller(K)(np.full((H, W), 2.0))  # the default (authors) cost
    assert int(np.argmax(labels.costs[0])) == Primitive.STRAIGHT
    assert labels.label[0] in (Primitive.LEFT_TURN, Primitive.RIGHT_TURN)


def test_paper_cost_also_turns_away_from_a_wall_ahead() -> None:
    # The printed integral charges straight and the forward turns about alike here (they stay
    # about as long near the wall); only the sharp turns escape it.
    labels = Labeller(K, CostParams.paper())(np.full((H, W), 2.0))
    costs = labels.costs[0]
    assert labels.label[0] in (Primitive.LEFT_TURN, Primitive.RIGHT_TURN)
    assert costs[Primitive.STRAIGHT] > 1.1 * costs[Primitive.LEFT_TURN]


@pytest.mark.parametrize("params", VARIANTS, ids=lambda p: p.variant)
def test_wall_close_on_the_left_makes_a_right_hand_primitive_cheapest(params) -> None:
    depth = plane_x(-0.6, slice(0, W // 2))  # a wall 0.6 m to the left
    label = int(Labeller(K, params)(depth).label[0])
    assert label in (Primitive.RIGHT_FORWARD, Primitive.RIGHT_TURN)


@pytest.mark.parametrize("params", VARIANTS, ids=lambda p: p.variant)
def test_empty_scene_costs_differ_by_smoothness_only(params) -> None:
    labeller = Labeller(K, params)
    empty = np.stack([np.zeros((H, W)), np.full((H, W), np.nan), np.full((H, W), 50.0)])
    labels = labeller(empty)
    for costs in labels.costs:
        np.testing.assert_allclose(costs, labeller.smooth)
    np.testing.assert_array_equal(labels.obstacle, 0.0)
    if params.variant == "authors":
        assert (labels.label == Primitive.STRAIGHT).all()
        np.testing.assert_allclose(labeller.smooth, [0.52, 0.2202, 0.16, 0.2202, 0.52], atol=1e-3)
    else:  # the printed f_smooth is the same for equal-length paths
        np.testing.assert_allclose(labeller.smooth, labeller.smooth[0])


def _rendered(n: int, family: str = "office", seed: int = 0) -> np.ndarray:
    world = generate_world(load_family(family), seed)
    cam, scene = Camera(SPEC), Scene(world)
    poses = free_poses(world, n, np.random.default_rng(seed))
    return np.stack([cam.render(scene, p).depth.copy() for p in poses])


@pytest.mark.parametrize("params", VARIANTS, ids=lambda p: p.variant)
def test_mirrored_depth_gives_the_mirrored_label(params) -> None:
    labeller = Labeller(K, params)
    depth = np.concatenate([_rendered(20, "office"), _rendered(20, "clutter")])
    a, b = labeller(depth), labeller(depth[:, :, ::-1])
    np.testing.assert_allclose(b.costs, a.costs[:, ::-1], rtol=1e-9, atol=1e-9)
    ordered = np.sort(a.costs, axis=1)
    unique = ordered[:, 1] - ordered[:, 0] > 1e-9
    assert unique.sum() > 30
    np.testing.assert_array_equal(b.label[unique], 4 - a.label[unique])


def test_invalid_pixels_never_create_obstacles() -> None:
    labeller = Labeller(K)
    depth = _rendered(6, "corridor")
    corrupted = depth.copy()
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.3
    values = rng.choice([0.0, np.nan, -1.0, 25.0], size=depth.shape)
    corrupted[holes] = values[holes]
    masked_cloud = [labeller.point_cloud(np.where(holes[i], 0.0, depth[i])) for i in range(6)]
    for i in range(6):
        cloud = labeller.point_cloud(corrupted[i])
        assert np.isfinite(cloud).all()
        assert cloud[:, 2].max() <= labeller.params.max_range
        np.testing.assert_allclose(
            labeller.label_cloud(cloud)[1], labeller.label_cloud(masked_cloud[i])[1]
        )


def test_cloud_pruning_is_exact() -> None:
    """Dropping same-depth pixels off the centre row changes no distance."""
    labeller = Labeller(K, CostParams.paper())
    for depth in _rendered(8, "office"):
        v, u = np.nonzero(depth > 0)
        z = depth[v, u]
        full = np.stack([(u + 0.5 - K.cx) * z / K.fx, (v + 0.5 - K.cy) * z / K.fy, z], 1)
        d_full, _ = cKDTree(full).query(
            labeller.path_points.reshape(-1, 3), distance_upper_bound=labeller.params.d_max
        )
        d = labeller.distances(labeller.point_cloud(depth)).ravel()
        assert len(labeller.point_cloud(depth)) < 0.6 * len(full)
        np.testing.assert_allclose(d, d_full)


def test_batch_equals_one_by_one() -> None:
    labeller = Labeller(K)
    depth = _rendered(5, "clutter")
    batch = labeller(depth)
    for i in range(5):
        one = labeller(depth[i])
        np.testing.assert_array_equal(one.costs[0], batch.costs[i])


@pytest.mark.expensive
@pytest.mark.parametrize("family", ["corridor", "office", "clutter"])
def test_rendered_labels_match_true_geometry_in_view(family, capsys) -> None:
    """Renderer + back-projection vs the true geometry in view: the same label on >= 99% of
    random poses. The denser view and the whole geometry are reported, not required."""
    agreement = label_agreement(family, worlds=4, poses_per_world=25)
    with capsys.disabled():
        print(
            f"\n{family}: label agreement over {agreement['poses']:.0f} poses: "
            + ", ".join(f"{k} {agreement[k]:.0%}" for k in COMPARISONS)
        )
    assert agreement["view"] >= 0.99


def test_unknown_cost_variant() -> None:
    with pytest.raises(ValueError, match="known: authors, paper"):
        CostParams.named("chomp")


def test_goal_term_weight_zero_is_the_paper_label_and_a_goal_turns_the_label() -> None:
    from dataclasses import replace

    depth = np.stack([np.zeros((H, W)), plane_x(-0.6, slice(0, W // 2))])
    paper = Labeller(K)(depth)
    zero = Labeller(K, replace(CostParams(), goal_weight=0.0))(depth, np.array([1.0, -1.0]))
    np.testing.assert_array_equal(paper.costs, zero.costs)
    goal = Labeller(K, replace(CostParams(), goal_weight=2.0))
    empty = np.zeros((2, H, W))  # nothing in view: only smoothness and the goal count
    left_right = goal(empty, np.array([1.2, -1.2])).label
    assert left_right[0] in (Primitive.LEFT_TURN, Primitive.LEFT_FORWARD)
    assert left_right[1] == 4 - left_right[0]  # mirror-symmetric
    assert goal(empty[:1], np.array([0.0])).label[0] == Primitive.STRAIGHT
    with pytest.raises(ValueError, match="goal_bearing"):
        goal(empty)
