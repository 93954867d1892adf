"""Pymunk physics for one world: the robot disc, static and moving obstacles, and a tracker.

The robot is a dynamic disc whose velocity a trajectory tracker sets at every physics tick
(velocity feed-forward along the primitive plus proportional position feedback); its heading
follows the path tangent, as the paper's quadrotor yaw did. A pymunk contact between the robot and
any obstacle is a collision and stops the flight.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk import lib as chipmunk  # the C functions pymunk's properties wrap

from rlnav.core import libm
from rlnav.sim.primitives import PrimitiveSet
from rlnav.world.world import ROBOT_RADIUS_M, World

PHYSICS_HZ = 40.0  # tracker / physics ticks per second
SUBSTEPS = 2  # pymunk steps per tick
SPEED_M_S = 1.0  # cruise speed along a primitive
TRACKER_GAIN = 8.0  # 1/s, proportional position feedback
ROBOT, OBSTACLE = 1, 2  # collision types
OBSTACLE_CATEGORY = 0b10
OBSTACLE_FILTER = pymunk.ShapeFilter(mask=OBSTACLE_CATEGORY)


@functools.lru_cache(maxsize=64)
def _tick_references(
    primitives: PrimitiveSet, action: int, distance: float
) -> tuple[int, np.ndarray]:
    """Ticks to fly ``distance`` m and the primitive's pose (robot frame) at the end of each,
    (n_ticks, 3); the same for every flight of that primitive, so computed once."""
    n_ticks = max(1, round(distance / (SPEED_M_S / PHYSICS_HZ)))
    refs = primitives.pose_at(action, np.arange(1, n_ticks + 1) * (distance / n_ticks))
    refs.flags.writeable = False
    return n_ticks, refs


@dataclass
class Flight:
    """Result of flying one primitive segment.

    Attributes:
        collided: the robot touched an obstacle.
        distance: metres flown.
        trajectory: (n, 2) positions at each tick, metres.
    """

    collided: bool
    distance: float
    trajectory: np.ndarray


class Simulator:
    """A pymunk space holding one world and the robot (see module doc)."""

    def __init__(self, world: World, radius: float = ROBOT_RADIUS_M) -> None:
        self.world = world
        self.time = 0.0
        self.collided = False
        self.space = pymunk.Space()
        static = self.space.static_body
        obstacle_filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
        shapes = [pymunk.Poly(static, poly.tolist()) for poly in world.obstacles]
        for shape in shapes:
            shape.collision_type = OBSTACLE
            shape.filter = obstacle_filter
        self.space.add(*shapes)  # in one call, in the same order as one by one
        self.movers: list[pymunk.Body] = []
        for m in world.moving:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(m.position(0.0))
            self._add_obstacle(pymunk.Poly(body, m.shape.tolist()))
            self.movers.append(body)
        self.robot = pymunk.Body(1.0, float("inf"))
        self.robot_shape = pymunk.Circle(self.robot, radius)
        self.robot_shape.collision_type = ROBOT
        self.robot_shape.filter = pymunk.ShapeFilter(categories=0b1)
        self.space.add(self.robot, self.robot_shape)
        self.space.on_collision(ROBOT, OBSTACLE, begin=self._on_contact)
        self.space.step(0.0)  # pymunk's checks of the added bodies (Chipmunk ignores dt = 0)

    def _add_obstacle(self, shape: pymunk.Shape) -> None:
        shape.collision_type = OBSTACLE
        shape.filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
        body = shape.body
        if body is not None and body.body_type == pymunk.Body.KINEMATIC:
            self.space.add(body)
        self.space.add(shape)

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.collided = True

    def reset(self, pose: np.ndarray) -> None:
        """Put the robot at ``pose`` = (x, y, heading), at rest, and restart the clock."""
        self.time = 0.0
        self.collided = False
        self.robot.position = (float(pose[0]), float(pose[1]))
        self.robot.angle = float(pose[2])
        self.robot.velocity = (0.0, 0.0)
        self._move_obstacles()
        self.space.reindex_shapes_for_body(self.robot)

    @property
    def pose(self) -> np.ndarray:
        """(x, y, heading) in metres and radians."""
        p = self.robot.position
        return np.array([p.x, p.y, self.robot.angle])

    def _move_obstacles(self) -> None:
        for body, m in zip(self.movers, self.world.moving, strict=True):
            body.position = tuple(m.position(self.time))
            body.velocity = tuple(m.velocity(self.time))
            self.space.reindex_shapes_for_body(body)

    def fly(self, primitives: PrimitiveSet, action: int, distance: float) -> Flight:
        """Track the first ``distance`` metres of primitive ``action`` from the current pose."""
        x0, y0, h0 = self.pose
        c, s = math.cos(h0), math.sin(h0)
        dt = 1.0 / PHYSICS_HZ
        n_ticks, refs = _tick_references(primitives, action, distance)
        world_refs = np.stack(
            [
                x0 + c * refs[:, 0] - s * refs[:, 1],
                y0 + s * refs[:, 0] + c * refs[:, 1],
                h0 + refs[:, 2],
            ],
            axis=1,
        )
        # Feed-forward velocity along the path tangent, plus proportional feedback towards
        # where the reference was at the start of the tick.
        feed = distance / n_ticks / dt
        ff = feed * np.stack([libm.cos(world_refs[:, 2]), libm.sin(world_refs[:, 2])], axis=1)
        aim = world_refs[:, :2] - ff * dt  # reference position at the start of each tick
        sub_dt = dt / SUBSTEPS
        # The tick loop calls Chipmunk directly: pymunk's property and Space.step wrappers cost
        # four times the physics here (40 steps per metre); the calls and their order are
        # pymunk's own. Space.step's bookkeeping (adds/removes deferred by callbacks,
        # post-step callbacks) has nothing to do: the contact callback only sets a flag.
        body, space = self.robot._body, self.space._space
        ffx, ffy = ff[:, 0].tolist(), ff[:, 1].tolist()
        aimx, aimy = aim[:, 0].tolist(), aim[:, 1].tolist()
        angles = world_refs[:, 2].tolist()
        movers = bool(self.movers)
        get_position, step = chipmunk.cpBodyGetPosition, chipmunk.cpSpaceStep
        t = self.time
        path = [(x0, y0)]
        for k in range(n_ticks):
            p = get_position(body)
            chipmunk.cpBodySetVelocity(
                body,
                (ffx[k] + TRACKER_GAIN * (aimx[k] - p.x), ffy[k] + TRACKER_GAIN * (aimy[k] - p.y)),
            )
            chipmunk.cpBodySetAngle(body, angles[k])
            for _ in range(SUBSTEPS):
                step(space, sub_dt)
                t += sub_dt
                if movers:
                    self.time = t
                    self._move_obstacles()
            p = get_position(body)
            path.append((p.x, p.y))
            if self.collided:
                break
        self.time = t
        points = np.array(path)
        flown = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        return Flight(collided=self.collided, distance=flown, trajectory=points[1:])

    def clearance(self, max_distance: float = 5.0) -> float:
        """Distance from the robot's edge to the nearest obstacle, metres (capped)."""
        p = self.robot.position
        hit = self.space.point_query_nearest((p.x, p.y), max_distance, OBSTACLE_FILTER)
        if hit is None:
            return max_distance - self.robot_shape.radius
        return float(hit.distance) - self.robot_shape.radius

    def ray_distance(
        self, origin: np.ndarray, direction: np.ndarray, max_distance: float = 50.0
    ) -> float | None:
        """Distance (m) along a unit ``direction`` to the first obstacle (pymunk segment query)."""
        end = origin + max_distance * direction
        hit = self.space.segment_query_first(
            (float(origin[0]), float(origin[1])),
            (float(end[0]), float(end[1])),
            0.0,
            OBSTACLE_FILTER,
        )
        if hit is None:
            return None
        return float(hit.alpha * max_distance)
