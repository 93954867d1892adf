import numpy as np
import pytest

from rlnav.sim.primitives import (
    DEFAULT_PRIMITIVES,
    POINTS_PER_PATH,
    Primitive,
    max_dispersion_set,
)


def _end(k: int, prims=DEFAULT_PRIMITIVES) -> tuple[float, float]:
    x, y, heading = prims.pose_at(k, prims.length(k))
    return float(np.rad2deg(heading)), float(np.rad2deg(np.arctan2(y, x)))


def test_enum_order_and_flip() -> None:
    assert [p.name for p in Primitive] == [
        "LEFT_TURN",
        "LEFT_FORWARD",
        "STRAIGHT",
        "RIGHT_FORWARD",
        "RIGHT_TURN",
    ]
    assert [p.flipped() for p in Primitive] == list(reversed(Primitive))


@pytest.mark.parametrize(
    ("k", "heading", "bearing"),
    [
        (Primitive.STRAIGHT, 0.0, 0.0),
        (Primitive.LEFT_FORWARD, 41.0, 23.8),
        (Primitive.RIGHT_FORWARD, -41.0, -23.8),
        (Primitive.LEFT_TURN, 105.5, 52.7),
        (Primitive.RIGHT_TURN, -105.5, -52.7),
    ],
)
def test_default_set_matches_released_shapes(k, heading, bearing) -> None:
    got_heading, got_bearing = _end(int(k))
    assert got_heading == pytest.approx(heading, abs=0.2)
    assert got_bearing == pytest.approx(bearing, abs=0.2)
    assert DEFAULT_PRIMITIVES.length(int(k)) == pytest.approx(2.44)


def test_samples_have_28_points_starting_at_the_robot() -> None:
    pts = DEFAULT_PRIMITIVES.sample()
    assert pts.shape == (5, POINTS_PER_PATH, 2)
    np.testing.assert_allclose(pts[:, 0], 0.0)
    seg = np.linalg.norm(np.diff(pts, axis=1), axis=-1)
    np.testing.assert_allclose(seg.sum(1), 2.44, rtol=2e-3)  # chords of arcs: just under


@pytest.mark.parametrize(
    "prims",
    [DEFAULT_PRIMITIVES, max_dispersion_set(3), max_dispersion_set(7), max_dispersion_set(9)],
)
def test_every_set_is_flip_symmetric(prims) -> None:
    pts = prims.sample()
    mirrored = pts * np.array([1.0, -1.0])
    for k in range(len(prims)):
        np.testing.assert_allclose(mirrored[k], pts[prims.flip_index(k)], atol=1e-12)
    # leftmost first: end bearings decrease
    bearings = [_end(k, prims)[1] for k in range(len(prims))]
    assert bearings == sorted(bearings, reverse=True)


def test_max_dispersion_spreads_out_and_can_u_turn() -> None:
    prims = max_dispersion_set(7, max_heading_change_deg=180.0)
    assert prims.names[3] == "straight"
    headings = sorted(abs(_end(k, prims)[0]) for k in range(7))
    assert headings[-1] == pytest.approx(180.0, abs=1.0)  # the U-turn the paper asks for
    pts = prims.sample()
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1).mean(-1)
    off = dist[~np.eye(7, dtype=bool)]
    assert off.min() > 0.2  # no two members nearly coincide


@pytest.mark.parametrize("n", [0, 2, 4])
def test_max_dispersion_rejects_even_sizes(n) -> None:
    with pytest.raises(ValueError, match="odd"):
        max_dispersion_set(n)
