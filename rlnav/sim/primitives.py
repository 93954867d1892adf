"""The motion primitives: the paper's five-way action space and a maximum-dispersion generator.

The default set reproduces the library the paper's authors released with their label code
(``path_library/path_five.txt``: 28 points a path, about 2.44 m long); see docs/design.md,
"Primitives and the cost label", and the paper, section "Create Dataset". Paths are in the robot
frame: x forward, y to the left, metres; headings in radians, positive to the left.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import TypeVar

import numpy as np

from rlnav.core import libm

PATH_LENGTH_M = 2.44  # length of every default primitive
POINTS_PER_PATH = 28  # samples a path, as in the authors' path_five.txt


class Primitive(IntEnum):
    """The five default primitives, ordered from the leftmost to the rightmost.

    | value | name            | curvature (rad/m)            | heading change |
    |-------|-----------------|------------------------------|----------------|
    | 0     | LEFT_TURN       | +0.755                       | +105.5 deg     |
    | 1     | LEFT_FORWARD    | +0.476 for 0.625 m, then +0.23 | +41 deg       |
    | 2     | STRAIGHT        | 0                            | 0              |
    | 3     | RIGHT_FORWARD   | mirror of LEFT_FORWARD       | -41 deg        |
    | 4     | RIGHT_TURN      | mirror of LEFT_TURN          | -105.5 deg     |

    A horizontal flip maps primitive ``k`` to ``4 - k`` (:meth:`flipped`;
    :meth:`PrimitiveSet.flip_index` for a set of any odd size).
    """

    LEFT_TURN = 0
    LEFT_FORWARD = 1
    STRAIGHT = 2
    RIGHT_FORWARD = 3
    RIGHT_TURN = 4

    def flipped(self) -> Primitive:
        """The mirror-image primitive under a horizontal flip."""
        return Primitive(len(Primitive) - 1 - int(self))


# A primitive is a chain of constant-curvature pieces: (length m, curvature rad/m).
Profile = tuple[tuple[float, float], ...]
IndexLike = TypeVar("IndexLike", int, np.ndarray)


def _mirror(profile: Profile) -> Profile:
    return tuple((length, -kappa) for length, kappa in profile)


_LEFT_TURN: Profile = ((PATH_LENGTH_M, 0.755),)
# 0.625 m and 0.2303 rad/m give the released path's 41.0 deg heading and 23.8 deg end bearing.
_LEFT_FORWARD: Profile = ((0.625, 0.476), (PATH_LENGTH_M - 0.625, 0.2303))
_STRAIGHT: Profile = ((PATH_LENGTH_M, 0.0),)


@dataclass(frozen=True)
class PrimitiveSet:
    """An ordered, flip-symmetric set of primitives, leftmost first.

    Attributes:
        profiles: one curvature profile per primitive: pieces of (length m, curvature rad/m).
        names: a display name per primitive.
    """

    profiles: tuple[Profile, ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.profiles) != len(self.names):
            raise ValueError(
                f"PrimitiveSet: {len(self.profiles)} profiles but {len(self.names)} names"
            )
        if len(self.profiles) % 2 != 1:
            raise ValueError(
                f"PrimitiveSet: a flip-symmetric set needs an odd size, got {len(self.profiles)}"
            )

    def __len__(self) -> int:
        return len(self.profiles)

    def length(self, k: int) -> float:
        """Arc length of primitive ``k`` in metres."""
        return float(sum(piece[0] for piece in self.profiles[k]))

    def pose_at(self, k: int, s: float | np.ndarray) -> np.ndarray:
        """Exact pose of primitive ``k`` at arc length ``s`` (m), clipped to the path.

        Returns an array (..., 3) of (x, y, heading) in the robot frame.
        """
        return profile_pose(self.profiles[k], s)

    def sample(self, n_points: int = POINTS_PER_PATH) -> np.ndarray:
        """Points sampled evenly in arc length, (n_primitives, n_points, 2), robot frame (m)."""
        return sample_profiles(self.profiles, n_points)

    def flip_index(self, k: IndexLike) -> IndexLike:
        """Index of the mirror image of primitive ``k`` (an int or an integer array)."""
        return len(self) - 1 - k

    def mirrored(self) -> PrimitiveSet:
        """The set mirrored left-right (equal to itself for a symmetric set)."""
        return PrimitiveSet(
            tuple(_mirror(p) for p in reversed(self.profiles)), tuple(reversed(self.names))
        )


DEFAULT_PRIMITIVES = PrimitiveSet(
    profiles=(_LEFT_TURN, _LEFT_FORWARD, _STRAIGHT, _mirror(_LEFT_FORWARD), _mirror(_LEFT_TURN)),
    names=tuple(p.name.lower() for p in Primitive),
)


def max_dispersion_set(
    n: int,
    length: float = PATH_LENGTH_M,
    max_heading_change_deg: float = 180.0,
    n_candidates: int = 181,
) -> PrimitiveSet:
    """A flip-symmetric set of ``n`` primitives chosen by maximum dispersion.

    Green and Kelly, "Toward optimal sampling in the space of paths" (ISRR 2007), as the
    paper used: from a dense fan of constant-curvature and two-piece candidates of equal
    length, start with straight and greedily add the candidate farthest from the set
    (distance = mean point-wise distance to its nearest member), with its mirror image.

    Args:
        n: set size, odd (straight plus mirrored pairs), at least 1.
        length: path length in metres.
        max_heading_change_deg: widest heading change of any candidate (180 gives a U-turn).
        n_candidates: candidates per family of the fan; an even count is rounded up to the
            next odd one, so that the fan holds straight and every candidate's mirror image.
    """
    if n < 1 or n % 2 != 1:
        raise ValueError(f"max_dispersion_set: n must be odd and >= 1, got {n}")
    kappa_max = np.deg2rad(max_heading_change_deg) / length
    # Built from one half and its mirror, so that the fan is exactly symmetric about straight.
    positive = np.linspace(0.0, kappa_max, n_candidates // 2 + 1)
    kappas = np.concatenate([-positive[:0:-1], positive])
    candidates: list[Profile] = [((length, float(k)),) for k in kappas]
    # Two-piece candidates: a sharper first third, then straighter (the released set's shape).
    candidates += [
        ((length / 3, float(k)), (2 * length / 3, float(k) / 2)) for k in kappas if k != 0.0
    ]
    points = sample_profiles(candidates)  # (C, P, 2)
    straight = len(positive) - 1  # kappas[straight] == 0.0
    chosen = [straight]
    while len(chosen) < n:
        dist = np.linalg.norm(points[:, None] - points[chosen][None], axis=-1).mean(-1)
        score = dist.min(axis=1)  # distance from each candidate to the chosen set
        score[chosen] = -1.0
        best = int(np.argmax(score))
        chosen += [best, _mirror_index(candidates, best)]
    profiles = sorted((candidates[i] for i in chosen), key=lambda p: -_end_heading(p))
    half = n // 2
    names = tuple(
        [f"left_{half - i}" for i in range(half)]
        + ["straight"]
        + [f"right_{i + 1}" for i in range(half)]
    )
    return PrimitiveSet(tuple(profiles), names)


def profile_pose(profile: Profile, s: float | np.ndarray) -> np.ndarray:
    """Exact (x, y, heading) at arc length ``s`` (m) along a curvature profile, shape (..., 3)."""
    total = sum(piece[0] for piece in profile)
    s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, total)
    x = np.zeros_like(s_arr)
    y = np.zeros_like(s_arr)
    heading = np.zeros_like(s_arr)
    start = 0.0
    for piece_len, kappa in profile:
        ds = np.clip(s_arr - start, 0.0, piece_len)  # distance flown inside this piece
        if abs(kappa) < 1e-12:
            dx, dy = ds * libm.cos(heading), ds * libm.sin(heading)
        else:
            dx = (libm.sin(heading + kappa * ds) - libm.sin(heading)) / kappa
            dy = (libm.cos(heading) - libm.cos(heading + kappa * ds)) / kappa
        x, y, heading = x + dx, y + dy, heading + kappa * ds
        start += piece_len
    return np.stack([x, y, heading], axis=-1)


def sample_profiles(
    profiles: tuple[Profile, ...] | list[Profile], n_points: int = POINTS_PER_PATH
) -> np.ndarray:
    """Points evenly spaced in arc length along each profile, (n_profiles, n_points, 2) m."""
    out = []
    for profile in profiles:
        total = sum(piece[0] for piece in profile)
        out.append(profile_pose(profile, np.linspace(0.0, total, n_points))[:, :2])
    return np.stack(out)


def _end_heading(profile: Profile) -> float:
    return float(sum(length * kappa for length, kappa in profile))


def _mirror_index(candidates: list[Profile], i: int) -> int:
    target = _mirror(candidates[i])
    for j, cand in enumerate(candidates):
        if len(cand) == len(target) and np.allclose(cand, target, atol=1e-9):
            return j
    raise AssertionError("candidate fan is not symmetric")
