"""CI: compile rlnav's numba kernels into their on-disk caches (beside the sources) while the
linters run. A fresh clone has none, and each of the test suite's worker processes would
otherwise compile the same kernels in its first tests. What is missed here is compiled by the
tests as before, so this only moves work, never changes it."""

import numpy as np

import rlnav.core.portable_math  # noqa: F401  (its C callbacks compile at import)
from rlnav.core import libm
from rlnav.data.labels import Intrinsics
from rlnav.data.rgbd import normals_from_depth
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.sim.env import NavEnv
from rlnav.world import known_families
from rlnav.world.config import load_family
from rlnav.world.families import generate_world

for name in libm._UFUNCS:  # each made (and cached) at its first use
    getattr(libm, name)
camera = Camera(CameraSpec(64, 80))
for family in known_families():
    world = generate_world(load_family(family), 0, moving_obstacles=1)
    start = world.route.point_at(0.0)
    camera.render(Scene(world), np.array([start[0], start[1], world.route.heading_at(0.0)]))
env = NavEnv("building", size=(64, 80))
env.reset(seed=0)
for action in range(5):
    env.step(action)
depth = np.full((16, 20), 2.0, np.float32)
normals_from_depth(depth, Intrinsics(20.0, 20.0, 10.0, 8.0))
