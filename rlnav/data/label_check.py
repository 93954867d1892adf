"""How far can the cost label from a rendered depth image be trusted?

Labels each random pose three more ways and counts agreement with the label of the rendered
frame: from the true geometry in the camera's view found without the renderer (pymunk rays,
planes in closed form; a consistency check of renderer and back-projection), from the same at
twice the resolution, and from the whole geometry around the robot (what the camera cannot see).
"""

from __future__ import annotations

import numpy as np

from rlnav.data.collect import random_valid_pose
from rlnav.data.labels import CostParams, Intrinsics, Labeller
from rlnav.data.truth import visible_cloud, world_cloud
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.sim.physics import Simulator
from rlnav.world.config import load_family
from rlnav.world.families import generate_world

COMPARISONS = ("view", "view 2x denser", "whole geometry")


def label_agreement(
    family: str,
    worlds: int = 4,
    poses_per_world: int = 25,
    seed: int = 0,
    params: CostParams | None = None,
    spec: CameraSpec | None = None,
) -> dict[str, float]:
    """Share of poses whose rendered-frame label equals each comparison's label, plus ``poses``."""
    spec = spec or CameraSpec()
    labeller = Labeller(Intrinsics.from_matrix(spec.intrinsics), params or CostParams())
    cam = Camera(spec)
    config = load_family(family)
    hits = dict.fromkeys(COMPARISONS, 0)
    n = 0
    rng = np.random.default_rng(seed)
    for w in range(worlds):
        world = generate_world(config, config.splits["train"].start + seed * 1000 + w)
        scene, sim = Scene(world), Simulator(world)
        for _ in range(poses_per_world):
            pose, _ = random_valid_pose(world, sim, rng, 0.8, np.deg2rad(60.0))
            rendered = int(labeller(cam.render(scene, pose).depth).label[0])
            clouds = {
                "view": visible_cloud(world, pose, spec, oversample=1),
                "view 2x denser": visible_cloud(world, pose, spec, oversample=2),
                "whole geometry": world_cloud(world, pose, spec),
            }
            for name, cloud in clouds.items():
                hits[name] += rendered == int(np.argmin(labeller.label_cloud(cloud)[1]))
            n += 1
    return {**{k: v / n for k, v in hits.items()}, "poses": float(n)}
