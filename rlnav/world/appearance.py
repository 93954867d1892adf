"""Procedural appearance of a world: colours, textures and a directional light.

Every randomised quantity is declared once in :data:`RANGES` as (default, low, high), as Miniworld's
``params.py`` does, so a reader sees the whole domain randomisation at a glance.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from rlnav.core import libm

TEXTURE_SIZE = 32  # texels along each side of a square, tiling texture
TEXTURE_KINDS = ("noise", "stripes", "checker", "bricks")
WALL_MATERIAL, FURNITURE_MATERIAL, MOVING_MATERIAL = 0, 1, 2  # obstacle materials
N_MATERIALS = 3
FLOOR, CEILING = 0, 1  # surface indices; wall material m is surface 2 + m

# name: (default, low, high)
RANGES: dict[str, tuple[float, float, float]] = {
    "saturation": (0.3, 0.05, 0.7),
    "value": (0.7, 0.35, 0.95),
    "texel_size_m": (0.15, 0.05, 0.5),  # metres covered by one texel
    "contrast": (0.4, 0.15, 0.7),  # share of the colour that the texture modulates
    "light_elevation_deg": (45.0, 20.0, 75.0),
    "ambient": (0.45, 0.3, 0.65),
}


@dataclass(frozen=True)
class Appearance:
    """What the camera needs to colour a world.

    Attributes:
        colours: (S, 3) float32 RGB in [0, 1] per surface (floor, ceiling, then materials).
        texture_ids: (S,) int32 index into ``textures`` per surface.
        texel_size: (S,) float64 metres per texel per surface.
        contrast: (S,) float64 texture modulation in [0, 1] (0 = textureless).
        textures: (K, T, T) float32 tiling textures in [0, 1].
        light: (3,) float64 unit direction the light travels, world frame (x, y, z up).
        ambient: light share that reaches every surface regardless of its orientation.
    """

    colours: np.ndarray
    texture_ids: np.ndarray
    texel_size: np.ndarray
    contrast: np.ndarray
    textures: np.ndarray
    light: np.ndarray
    ambient: float

    def mirrored(self) -> Appearance:
        """Appearance for the world mirrored about the x axis (y -> -y).

        Floor and ceiling textures are indexed by world (x, y), so their tiles flip along y;
        wall textures are indexed by distance along the edge and need no change.
        """
        light = self.light * np.array([1.0, -1.0, 1.0])
        ids = self.texture_ids.copy()
        extra = []
        for surface in (FLOOR, CEILING):
            extra.append(self.textures[self.texture_ids[surface]][::-1])
            ids[surface] = len(self.textures) + len(extra) - 1
        return replace(
            self,
            textures=np.concatenate([self.textures, np.stack(extra)]),
            texture_ids=ids,
            light=light,
        )


@functools.lru_cache(maxsize=4)
def _texel_grids(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column indices (size, size) and the noise textures' Gaussian low-pass filter."""
    i, j = np.mgrid[0:size, 0:size]
    f = np.fft.fftfreq(size)
    lowpass = libm.exp(-(f[:, None] ** 2 + f[None, :] ** 2) / (2 * 0.08**2))
    for a in (i, j, lowpass):
        a.flags.writeable = False
    return i, j, lowpass


def make_texture(kind: str, rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A tiling (size, size) float32 texture in [0, 1] of the given kind."""
    if kind == "noise":
        lowpass = _texel_grids(size)[2]
        white = rng.standard_normal((size, size))
        tex = np.real(np.fft.ifft2(np.fft.fft2(white) * lowpass))  # periodic, so it tiles
    elif kind in ("stripes", "checker"):
        # = rng.choice([4, 8, 16]) (the same draw); the pattern is fixed by it
        return _pattern(kind, (4, 8, 16)[int(rng.integers(3))], size).copy()
    elif kind == "bricks":
        tex = np.where(_mortar(size), 0.0, 0.8 + 0.2 * rng.random((size, size)))
    else:
        raise ValueError(f"unknown texture kind {kind!r}; known: {', '.join(TEXTURE_KINDS)}")
    return _normalised(tex)


def _normalised(tex: np.ndarray) -> np.ndarray:
    lo, hi = tex.min(), tex.max()
    return ((tex - lo) / max(hi - lo, 1e-9)).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _pattern(kind: str, period: int, size: int) -> np.ndarray:
    """The stripes or checker texture of a period (texels); it draws nothing."""
    i, j, _ = _texel_grids(size)
    if kind == "stripes":
        tex = (libm.sin(2 * np.pi * j / period) > 0).astype(np.float64)
    else:
        tex = ((i // period + j // period) % 2).astype(np.float64)
    out = _normalised(tex)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=4)
def _mortar(size: int) -> np.ndarray:
    """Where the bricks texture has mortar: every 8th row, every 16th column offset by 8 on
    alternate courses."""
    i, j, _ = _texel_grids(size)
    h = 8
    offset = np.where((i // h) % 2 == 1, 8, 0)
    mortar = (i % h == 0) | ((j + offset) % 16 == 0)
    mortar.flags.writeable = False
    return mortar


def _uniform(rng: np.random.Generator, name: str, n: int | None = None) -> np.ndarray:
    _, lo, hi = RANGES[name]
    return rng.uniform(lo, hi, n)


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    k = (np.array([5.0, 3.0, 1.0])[None] + h[:, None] * 6.0) % 6.0
    return v[:, None] - v[:, None] * s[:, None] * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)


def random_appearance(rng: np.random.Generator, textured: bool = True) -> Appearance:
    """Draw a world's appearance from :data:`RANGES` (domain randomisation)."""
    n_surfaces = 2 + N_MATERIALS
    colours = _hsv_to_rgb(
        rng.random(n_surfaces),
        _uniform(rng, "saturation", n_surfaces),
        _uniform(rng, "value", n_surfaces),
    ).astype(np.float32)
    kinds = rng.choice(len(TEXTURE_KINDS), n_surfaces)
    textures = np.stack([make_texture(TEXTURE_KINDS[k], rng) for k in kinds])
    elevation = math.radians(_uniform(rng, "light_elevation_deg"))
    azimuth = rng.uniform(0.0, 2 * np.pi)
    light = -np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    contrast = _uniform(rng, "contrast", n_surfaces) if textured else np.zeros(n_surfaces)
    return Appearance(
        colours=colours,
        texture_ids=np.arange(n_surfaces, dtype=np.int32),
        texel_size=_uniform(rng, "texel_size_m", n_surfaces),
        contrast=contrast,
        textures=textures,
        light=light,
        ambient=float(_uniform(rng, "ambient")),
    )
