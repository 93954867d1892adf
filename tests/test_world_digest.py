"""Speed work on world generation and physics must not change a single world or flight: the
committed results (and every user's) were made with these worlds. The digests below were
computed by the code before the compiled and plain-float fast paths; a change that alters
any float of a world's geometry, appearance, or of a flight's poses and rewards fails here."""

import hashlib

import numpy as np
import pytest

from rlnav.sim.env import NavEnv
from rlnav.world import generate_world, load_family
from rlnav.world.route import Route

GOLDEN = {
    "corridor": "4dc93a7a172e2d384694ee0729cab07d087f80dded5eda262cc696aedb17897e",
    "office": "ba0b8efc05fbd3dd8b3aa1dafe7988caf746953547b425af5c8b408e6016189e",
    "clutter": "a10c4cce5ad06a417afa1f25bd8fa9ce1c4e5e557d44e84abe17b4642c380160",
    "mixed": "7b2bc2bf1b457fe8ecc3a437769897d9b9564329c199d232d529ddd6f2f2fd28",
}


def _digest(family: str) -> str:
    h = hashlib.sha256()

    def add(a: object) -> None:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())

    config = load_family(family)
    for seed in range(12):
        world = generate_world(config, seed, moving_obstacles=2 if seed % 4 == 0 else 0)
        for poly in world.obstacles:
            add(poly)
        add(world.materials)
        add(world.route.points)
        look = world.appearance
        for a in (look.colours, look.textures, look.light, look.texel_size, look.contrast):
            add(a)
        for m in world.moving:
            add(m.shape), add(m.start), add(m.end), add([m.speed, m.phase])
    for moving in (0, 2):
        env = NavEnv(family, size=(16, 20), goal=True, moving_obstacles=moving)
        rng = np.random.default_rng(5)
        env.reset(seed=3)
        for _ in range(120):
            obs, reward, term, trunc, info = env.step(int(rng.integers(5)))
            add(obs["goal"]), add([reward, info["clearance"], info["s"]]), add(info["pose"])
            if term or trunc:
                env.reset()
    return h.hexdigest()


@pytest.mark.parametrize("family", sorted(GOLDEN))
def test_worlds_and_flights_are_unchanged(family: str) -> None:
    assert _digest(family) == GOLDEN[family]


def test_route_projection_equals_the_vectorised_formula() -> None:
    """Route.project runs on plain floats; it must give the vectorised definition's numbers."""

    def reference(route: Route, p: np.ndarray, s_hint: float | None) -> tuple[float, float]:
        a, b = route.points[:-1], route.points[1:]
        ab = b - a
        seg_len2 = np.maximum((ab**2).sum(1), 1e-12)
        lam = np.clip(((p - a) * ab).sum(1) / seg_len2, 0.0, 1.0)
        dist = np.linalg.norm(a + lam[:, None] * ab - p, axis=1)
        if s_hint is not None:
            lo, hi = s_hint - 2.0, s_hint + 3.0
            outside = (route.cumulative[1:] < lo) | (route.cumulative[:-1] > hi)
            if not outside.all():
                dist = np.where(outside, np.inf, dist)
        i = int(np.argmin(dist))
        return float(route.cumulative[i] + lam[i] * np.sqrt(seg_len2[i])), float(dist[i])

    rng = np.random.default_rng(0)
    for family in ("corridor", "office", "clutter"):
        for seed in range(6):
            route = generate_world(load_family(family), seed).route
            for k in range(200):
                s = rng.uniform(-1.0, route.length + 1.0)
                p = route.point_at(s) + rng.normal(0.0, 0.7, 2)
                hint = float(s + rng.normal(0.0, 1.5)) if k % 3 else None
                assert route.project(p, s_hint=hint) == reference(route, p, hint)
