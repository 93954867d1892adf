"""Pymunk physics for one world: the robot disc, static and moving obstacles, and a tracker.

The robot is a dynamic disc whose velocity a trajectory tracker sets at every physics tick
(velocity feed-forward along the primitive plus proportional position feedback); its heading
follows the path tangent, as the paper's quadrotor yaw did. A pymunk contact between the robot and
any obstacle is a collision and stops the flight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk

from rlnav.primitives import PrimitiveSet
from rlnav.world.world import ROBOT_RADIUS_M, World

PHYSICS_HZ = 40.0  # tracker / physics ticks per second
SUBSTEPS = 2  # pymunk steps per tick
SPEED_M_S = 1.0  # cruise speed along a primitive
TRACKER_GAIN = 8.0  # 1/s, proportional position feedback
ROBOT, OBSTACLE = 1, 2  # collision types
OBSTACLE_CATEGORY = 0b10
OBSTACLE_FILTER = pymunk.ShapeFilter(mask=OBSTACLE_CATEGORY)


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
        for poly in world.obstacles:
            self._add_obstacle(pymunk.Poly(static, [tuple(v) for v in poly]))
        self.movers: list[pymunk.Body] = []
        for m in world.moving:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(m.position(0.0))
            self._add_obstacle(pymunk.Poly(body, [tuple(v) for v in m.shape]))
            self.movers.append(body)
        self.robot = pymunk.Body(1.0, float("inf"))
        self.robot_shape = pymunk.Circle(self.robot, radius)
        self.robot_shape.collision_type = ROBOT
        self.robot_shape.filter = pymunk.ShapeFilter(categories=0b1)
        self.space.add(self.robot, self.robot_shape)
        self.space.on_collision(ROBOT, OBSTACLE, begin=self._on_contact)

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
        c, s = np.cos(h0), np.sin(h0)
        dt = 1.0 / PHYSICS_HZ
        n_ticks = max(1, round(distance / (SPEED_M_S * dt)))
        refs = primitives.pose_at(action, np.arange(1, n_ticks + 1) * (distance / n_ticks))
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
        ff = feed * np.stack([np.cos(world_refs[:, 2]), np.sin(world_refs[:, 2])], axis=1)
        aim = world_refs[:, :2] - ff * dt  # reference position at the start of each tick
        trajectory = np.empty((n_ticks, 2))
        start = np.array([x0, y0])
        ticks = 0
        sub_dt = dt / SUBSTEPS
        for k in range(n_ticks):
            p = self.robot.position
            self.robot.velocity = (
                float(ff[k, 0] + TRACKER_GAIN * (aim[k, 0] - p.x)),
                float(ff[k, 1] + TRACKER_GAIN * (aim[k, 1] - p.y)),
            )
            self.robot.angle = float(world_refs[k, 2])
            for _ in range(SUBSTEPS):
                self.space.step(sub_dt)
                self.time += sub_dt
                if self.movers:
                    self._move_obstacles()
            p = self.robot.position
            trajectory[k] = (p.x, p.y)
            ticks = k + 1
            if self.collided:
                break
        path = trajectory[:ticks]
        flown = float(np.linalg.norm(np.diff(np.vstack([start, path]), axis=0), axis=1).sum())
        return Flight(collided=self.collided, distance=flown, trajectory=path)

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
