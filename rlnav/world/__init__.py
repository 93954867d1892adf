"""Pymunk route worlds: geometry, families, appearance and the passability planner."""

from rlnav.world.config import ConfigError, FamilyConfig, known_families, load_family
from rlnav.world.families import generate_world
from rlnav.world.passability import Passability, check_passable
from rlnav.world.route import Route
from rlnav.world.world import (
    CAMERA_HEIGHT_M,
    ROBOT_RADIUS_M,
    MovingObstacle,
    World,
    WorldGenerationError,
)

__all__ = [
    "CAMERA_HEIGHT_M",
    "ROBOT_RADIUS_M",
    "ConfigError",
    "FamilyConfig",
    "MovingObstacle",
    "Passability",
    "Route",
    "World",
    "WorldGenerationError",
    "check_passable",
    "generate_world",
    "known_families",
    "load_family",
]
