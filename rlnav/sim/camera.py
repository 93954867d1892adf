"""The raycast camera: RGB, exact z-depth and surface normals of an extruded 2-D world.

One ray per image column is cast against the wall edges it can meet; the nearest hit's z-depth
then decides, row by row, whether a pixel sees the wall or the floor / ceiling plane, whose
depth per row is closed-form. A ray meets an obstacle's outer faces only: the world's polygons
are counter-clockwise and the camera is outside them, so the first edge a ray meets is one it
goes in by (at a vertex where such a face meets one the ray would leave by, the face it goes
in by), and edges whose outer face looks away from it are never tested (a moving obstacle,
whose polygon may be either way round, is seen from both sides). The edges a ray can
meet are found one of two ways, which give the same frame bit for bit: in a small world each
frame drops the edges wholly behind the camera, outside its field of view or facing away from
it and lists the rest for the columns between their ends (a pass over every edge, cheapest for
a few dozen); in a large one (:data:`WALK_MIN_EDGES` and more, a building) the frame lists
that way only the static edges of the grid cells in view up to :data:`NEAR_DEPTH_M`, and a
column whose nearest hit is not inside those cells walks the cells its ray crosses after them,
nearest first, to the first hit before the next cell: a cost that follows the walls near the
camera instead of the world's size. Work that pixels share is done once, in the same
arithmetic, so frames are the same bit for bit as per-pixel code gives (a test renders that
code, which tests both faces of every edge, beside the kernel): divisions once per frame; the
floor's and ceiling's colour per texel once per scene (their light is uniform); a wall's colour
per texel row once per column where its rows outnumber its texels; depth and normals written
row by row, the buffers' order. The kernel is compiled with numba (cached on disk), which
measured several times faster than the same work as numpy array expressions at these image
sizes (see ``rlnav bench env``). Pinhole model with square pixels;
OpenCV camera axes: x right, y down, z forward. See docs/design.md, "The world and the camera".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from rlnav.world.appearance import CEILING, FLOOR, MOVING_MATERIAL, TEXTURE_SIZE
from rlnav.world.world import CAMERA_HEIGHT_M, World

NYU_KINECT_HFOV_DEG = 2 * math.degrees(math.atan(320 / 518.86))  # ~63.3 deg at fx 518.86, 640 px
MAX_DEPTH_M = 10.0  # depth is clipped here (NYUv2's Kinect range)
TEXEL_MASK = TEXTURE_SIZE - 1  # texel index modulo the tiling size, a power of two
GRID_CELL_M = 1.0  # side of the static edges' grid cells, metres
GRID_PAD_M = 1e-6  # an edge is listed in every cell its bounding box, grown by this, meets
# a column's walk stops once its nearest hit is this much (in z-depth, metres) before the next
# cell: more than the pad and the walk's rounding, so no edge it skips could be as near
GRID_STOP_M = 1e-5
# worlds of this many static edges and more use the grid; fewer list the edges in view each
# frame (see docs/speed.md for the measurement behind the number)
WALK_MIN_EDGES = 224
# with the grid, the cells in view up to this z-depth (m) are listed as a small world's edges are
NEAR_DEPTH_M = 5.0
# an edge is dropped as facing away when the camera is this far (m^2: the cross product of the
# edge and the camera's offset) inside its line: far more than the products' rounding, so
# every ray's test would reject it too
BACK_FACE_MARGIN = 1e-9
N_QUADRANTS = 4  # a ray's quadrant: 1 if dx > 0, plus 2 if dy > 0
assert TEXTURE_SIZE & TEXEL_MASK == 0, "the texture size must be a power of two"


@dataclass(frozen=True)
class CameraSpec:
    """Image size and optics.

    Attributes:
        height, width: pixels (default 64 x 80).
        hfov_deg: horizontal field of view, degrees (default NYUv2's Kinect, ~63.3).
        max_depth_m: depth is clipped to this range, metres.
        mount_height_m: camera height above the floor, metres.
    """

    height: int = 64
    width: int = 80
    hfov_deg: float = NYU_KINECT_HFOV_DEG
    max_depth_m: float = MAX_DEPTH_M
    mount_height_m: float = CAMERA_HEIGHT_M

    def __post_init__(self) -> None:
        if self.height < 1 or self.width < 1:
            raise ValueError(f"camera size must be positive, got {self.height}x{self.width}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"camera fov must lie in [1, 170] degrees, got {self.hfov_deg}")

    @property
    def fx(self) -> float:
        """Focal length in pixels (fy is equal: square pixels)."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def intrinsics(self) -> np.ndarray:
        """The 3x3 pinhole matrix K (pixel centres at integer + 0.5)."""
        return np.array(
            [[self.fx, 0.0, self.width / 2], [0.0, self.fx, self.height / 2], [0.0, 0.0, 1.0]]
        )

    def ray_slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates of pixel centres: x per column (W,), y per row (H,)."""
        f = self.fx
        return (
            (np.arange(self.width) + 0.5 - self.width / 2) / f,
            (np.arange(self.height) + 0.5 - self.height / 2) / f,
        )


@dataclass
class Scene:
    """A world's edges laid out for the kernel, plus moving obstacles' edges when they move.

    Attributes:
        edges: (E, 4) float64 rows (ax, ay, bx, by), static edges first.
        texture_u: (E, 2) wall texture coordinate (u at a, du/dlambda), metres.
        surfaces: (E,) int32 surface index (2 + material) per edge.
        n_static: how many of the rows are static.
        grid_origin: (2,) the static edges' grid's lower-left corner, metres.
        grid_shape: (nx, ny) its cells (of :data:`GRID_CELL_M`).
        cell_start, cell_edges: the static edges listed by ray quadrant and cell, as
            compressed rows: for rays of quadrant ``q`` (1 if dx > 0, plus 2 if dy > 0), cell
            ``c = iy * nx + ix`` lists ``cell_edges[cell_start[r]:cell_start[r + 1]]`` with
            ``r = q * (nx * ny + 1) + c``: the edges whose padded bounding box meets the cell
            and whose outer face such a ray can meet.
        plane_colours: (2, T, T, 3) uint8 floor and ceiling colour per texel [plane, v, u].
    """

    world: World
    edges: np.ndarray = field(init=False)
    texture_u: np.ndarray = field(init=False)
    surfaces: np.ndarray = field(init=False)
    n_static: int = field(init=False)
    grid_origin: np.ndarray = field(init=False)
    grid_shape: tuple[int, int] = field(init=False)
    cell_start: np.ndarray = field(init=False)
    cell_edges: np.ndarray = field(init=False)
    plane_colours: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        w = self.world
        self.n_static = len(w.edges)
        n_moving = sum(len(m.shape) for m in w.moving)
        self.edges = np.zeros((self.n_static + n_moving, 4))
        self.texture_u = np.zeros((self.n_static + n_moving, 2))
        self.surfaces = np.full(self.n_static + n_moving, 2 + MOVING_MATERIAL, dtype=np.int32)
        self.edges[: self.n_static] = w.edges
        self.texture_u[: self.n_static] = w.edge_texture_u
        self.surfaces[: self.n_static] = 2 + w.edge_materials
        self._build_grid()
        app = w.appearance
        self.plane_colours = _plane_colours(
            app.colours, app.texture_ids, app.contrast, app.textures, app.light, app.ambient
        )
        self.set_time(0.0)

    def _build_grid(self) -> None:
        """List each static edge in the grid cells its (padded) bounding box meets."""
        static = self.edges[: self.n_static]
        if len(static):
            xy = static.reshape(-1, 2)
            lo, hi = xy.min(axis=0) - 2 * GRID_PAD_M, xy.max(axis=0) + 2 * GRID_PAD_M
        else:
            lo, hi = np.zeros(2), np.full(2, GRID_CELL_M)
        nx, ny = (int(n) for n in np.floor((hi - lo) / GRID_CELL_M).astype(np.int64) + 1)
        self.grid_origin, self.grid_shape = lo, (nx, ny)
        self.cell_start, self.cell_edges = _grid_lists(static, lo[0], lo[1], nx, ny)

    def set_time(self, t: float) -> None:
        """Move the moving obstacles' edges to where they are ``t`` seconds into the episode."""
        row = self.n_static
        for m in self.world.moving:
            poly = m.shape + m.position(t)
            k = len(poly)
            self.edges[row : row + k, :2] = poly
            self.edges[row : row + k, 2:] = np.roll(poly, -1, axis=0)
            self.texture_u[row : row + k, 1] = np.linalg.norm(
                np.roll(poly, -1, axis=0) - poly, axis=1
            )
            row += k


@dataclass
class Frame:
    """One rendered frame. Arrays are the camera's buffers: copy them to keep them.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 z-depth, metres, clipped to the max range.
        normal: (H, W, 3) float32 unit normals, camera frame (x right, y down, z forward).
    """

    rgb: np.ndarray
    depth: np.ndarray
    normal: np.ndarray


class Camera:
    """Renders :class:`Frame` s of a :class:`Scene` from a robot pose (see module doc)."""

    def __init__(self, spec: CameraSpec | None = None) -> None:
        self.spec = spec or CameraSpec()
        h, w = self.spec.height, self.spec.width
        self._xs, self._ys = self.spec.ray_slopes()
        self._frame = Frame(
            rgb=np.zeros((h, w, 3), np.uint8),
            depth=np.zeros((h, w), np.float32),
            normal=np.zeros((h, w, 3), np.float32),
        )

    def render(self, scene: Scene, pose: np.ndarray, rgb: bool = True) -> Frame:
        """Render from ``pose`` = (x, y, heading) in metres and radians.

        With ``rgb=False`` only depth and normals are computed (the rgb buffer is left as is).
        """
        world, app = scene.world, scene.world.appearance
        if not 0.0 < self.spec.mount_height_m < world.ceiling_height:
            # the kernel's rows see the ceiling, a wall, then the floor, in that order
            raise ValueError(
                f"camera mount height {self.spec.mount_height_m} m must lie between the floor "
                f"and the world's ceiling ({world.ceiling_height} m)"
            )
        _render_kernel(
            float(pose[0]),
            float(pose[1]),
            math.cos(pose[2]),
            math.sin(pose[2]),
            self.spec.mount_height_m,
            world.ceiling_height,
            self.spec.max_depth_m,
            self._xs,
            self._ys,
            scene.edges,
            scene.texture_u,
            scene.surfaces,
            scene.n_static,
            scene.n_static >= WALK_MIN_EDGES,
            float(scene.grid_origin[0]),
            float(scene.grid_origin[1]),
            scene.grid_shape[0],
            scene.grid_shape[1],
            scene.cell_start,
            scene.cell_edges,
            app.colours,
            app.texture_ids,
            app.texel_size,
            app.contrast,
            app.textures,
            app.light,
            app.ambient,
            scene.plane_colours,
            rgb,
            self._frame.rgb,
            self._frame.depth,
            self._frame.normal,
        )
        return self._frame


@numba.njit(cache=True, nogil=True, inline="always")
def _facing(ax: float, ay: float, bx: float, by: float) -> int:
    """Which rays can meet the outer face of edge ``(a, b)`` of a counter-clockwise polygon
    (its outward normal is ``(by - ay, ax - bx)``): 0 those going up y (its face looks down
    y), 1 down y, 2 down x, 3 up x, 4 (not along an axis) rays of any quadrant."""
    if ay == by:
        if bx > ax:
            return 0
        if bx < ax:
            return 1
    elif ax == bx:
        if by > ay:
            return 2
        return 3
    return 4


@numba.njit(cache=True, nogil=True, inline="always")
def _faces_quadrant(facing: int, quadrant: int) -> bool:
    """Whether a ray of ``quadrant`` (1 if dx > 0, plus 2 if dy > 0) can meet the outer face
    of an edge of ``facing`` (see :func:`_facing`). A ray along an axis (dx or dy 0) is
    parallel to the edges it is not given, which it cannot meet either."""
    if facing == 4:
        return True
    if facing < 2:
        return facing == (0 if quadrant & 2 else 1)
    return facing == (3 if quadrant & 1 else 2)


@numba.njit(cache=True, nogil=True)
def _grid_lists(
    edges: np.ndarray, x0: float, y0: float, nx: int, ny: int
) -> tuple[np.ndarray, np.ndarray]:
    """For each ray quadrant and each cell (``GRID_CELL_M`` squares from ``(x0, y0)``, ``nx``
    by ``ny``), the edges of counter-clockwise polygons whose bounding box grown by
    ``GRID_PAD_M`` meets the cell and whose outer face a ray of that quadrant can meet, as
    compressed rows (see :class:`Scene`), each row's in edge order."""
    n = edges.shape[0]
    n_cells = nx * ny
    box = np.empty((n, 5), np.int64)
    counts = np.zeros(N_QUADRANTS * (n_cells + 1) + 1, np.int64)
    for e in range(n):
        ax, ay, bx, by = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        box[e, 0] = max(0, math.floor((min(ax, bx) - GRID_PAD_M - x0) / GRID_CELL_M))
        box[e, 1] = min(nx - 1, math.floor((max(ax, bx) + GRID_PAD_M - x0) / GRID_CELL_M))
        box[e, 2] = max(0, math.floor((min(ay, by) - GRID_PAD_M - y0) / GRID_CELL_M))
        box[e, 3] = min(ny - 1, math.floor((max(ay, by) + GRID_PAD_M - y0) / GRID_CELL_M))
        box[e, 4] = _facing(ax, ay, bx, by)
    for q in range(N_QUADRANTS):
        for e in range(n):
            if _faces_quadrant(box[e, 4], q):
                for k in range(box[e, 2], box[e, 3] + 1):
                    for i in range(box[e, 0], box[e, 1] + 1):
                        counts[q * (n_cells + 1) + k * nx + i + 1] += 1
    for r in range(N_QUADRANTS * (n_cells + 1)):
        counts[r + 1] += counts[r]
    listed = np.empty(counts[N_QUADRANTS * (n_cells + 1)], np.int64)
    fill = counts.copy()
    for q in range(N_QUADRANTS):
        for e in range(n):
            if _faces_quadrant(box[e, 4], q):
                for k in range(box[e, 2], box[e, 3] + 1):
                    for i in range(box[e, 0], box[e, 1] + 1):
                        r = q * (n_cells + 1) + k * nx + i
                        listed[fill[r]] = e
                        fill[r] += 1
    return counts, listed


@numba.njit(cache=True, nogil=True)
def _texel_colour(
    colours: np.ndarray, surface: int, contrast: float, texel: float, light: float
) -> tuple[np.uint8, np.uint8, np.uint8]:
    """RGB of ``surface`` where its texture reads ``texel`` (in [0, 1]) and ``light`` falls."""
    gain = ((1.0 - contrast) + contrast * texel) * light * 255.0
    r = np.uint8(min(255.0, max(0.0, colours[surface, 0] * gain)) + 0.5)
    g = np.uint8(min(255.0, max(0.0, colours[surface, 1] * gain)) + 0.5)
    b = np.uint8(min(255.0, max(0.0, colours[surface, 2] * gain)) + 0.5)
    return r, g, b


@numba.njit(cache=True, nogil=True)
def _plane_colours(
    colours: np.ndarray,
    texture_ids: np.ndarray,
    contrast: np.ndarray,
    textures: np.ndarray,
    light: np.ndarray,
    ambient: float,
) -> np.ndarray:
    """The floor's and the ceiling's colour per texel, (2, T, T, 3) uint8 indexed [plane, v,
    u]: their light is the same everywhere, so a pixel's colour is its texel's."""
    out = np.empty((2, TEXTURE_SIZE, TEXTURE_SIZE, 3), np.uint8)
    for plane in (FLOOR, CEILING):
        up = -light[2] if plane == FLOOR else light[2]
        plane_light = ambient + (1.0 - ambient) * max(0.0, up)
        k = texture_ids[plane]
        c = contrast[plane]
        for v in range(TEXTURE_SIZE):
            for u in range(TEXTURE_SIZE):
                out[plane, v, u] = _texel_colour(colours, plane, c, textures[k, v, u], plane_light)
    return out


@numba.njit(cache=True, nogil=True)
def _shade_plane(
    rgb: np.ndarray,
    j: int,
    row0: int,
    row1: int,
    plane: int,
    cam_x: float,
    cam_y: float,
    dx: float,
    dy: float,
    planes: np.ndarray,
    inv_texel: np.ndarray,
    plane_colours: np.ndarray,
) -> None:
    """Colour rows ``row0:row1`` of column ``j``, which see the floor or the ceiling
    (``plane``) at z-depth ``planes[i]`` along the column's ray ``(dx, dy)``."""
    inv = inv_texel[plane]
    for i in range(row0, row1):
        plane_z = planes[i]
        u = math.floor((cam_x + plane_z * dx) * inv) & TEXEL_MASK
        v = math.floor((cam_y + plane_z * dy) * inv) & TEXEL_MASK
        rgb[i, j, 0] = plane_colours[plane, v, u, 0]
        rgb[i, j, 1] = plane_colours[plane, v, u, 1]
        rgb[i, j, 2] = plane_colours[plane, v, u, 2]


@numba.njit(cache=True, nogil=True)
def _count_below(xs: np.ndarray, v: float, inclusive: bool) -> int:
    """How many of the ascending ``xs`` are < ``v`` (<= with ``inclusive``): numpy's
    ``searchsorted`` left (right), found from the uniform slopes' step and then corrected, so
    the answer is exact for any ascending ``xs`` and costs a step or two for the camera's."""
    n = xs.shape[0]
    j = 0
    if n > 1 and xs[1] > xs[0]:  # a first guess from the step; the loops below make it exact
        g = (v - xs[0]) / (xs[1] - xs[0])
        j = 0 if not g > 0.0 else (n if g >= n else math.ceil(g))
    if inclusive:
        while j > 0 and xs[j - 1] > v:
            j -= 1
        while j < n and xs[j] <= v:
            j += 1
    else:
        while j > 0 and xs[j - 1] >= v:
            j -= 1
        while j < n and xs[j] < v:
            j += 1
    return j


@numba.njit(cache=True, nogil=True, inline="always")
def _grid_crossings(d: float, cell: int, grid_start: float, cam: float) -> tuple[float, float]:
    """Along one axis, for a ray from ``cam`` with direction component ``d`` in grid cell
    ``cell`` (cells of :data:`GRID_CELL_M` from ``grid_start``): the ray parameter of its first
    grid line crossing and the parameter between crossings (both inf when ``d`` is 0)."""
    if d == 0.0:
        return np.inf, np.inf
    inv = 1.0 / d
    first = (grid_start + (cell + (1 if d > 0.0 else 0)) * GRID_CELL_M - cam) * inv
    return first, GRID_CELL_M * abs(inv)


@numba.njit(cache=True, nogil=True, inline="always")
def _nearer_hit(
    edges: np.ndarray,
    e: int,
    cam_x: float,
    cam_y: float,
    dx: float,
    dy: float,
    best_t: float,
    best_e: int,
    one_sided: bool,
) -> tuple[float, float]:
    """Where the ray ``(cam_x, cam_y) + t (dx, dy)`` meets edge ``e``: ``(t, lam)`` with ``lam``
    in [0, 1] along the edge, if it is nearer than ``best_t`` (a tie goes to the lower edge
    index, ``best_e`` or ``e``), else ``(-1, 0)``. ``t`` is the z-depth (``d`` = forward +
    x * right). A ``one_sided`` edge (of a counter-clockwise polygon) is met on its outer face
    only, where the ray goes into the polygon."""
    ax = edges[e, 0]
    ay = edges[e, 1]
    ex = edges[e, 2] - ax
    ey = edges[e, 3] - ay
    denom = dx * ey - dy * ex
    if denom == 0.0 or (one_sided and denom > 0.0):
        return -1.0, 0.0
    wx = ax - cam_x
    wy = ay - cam_y
    t = (wx * ey - wy * ex) / denom
    if t <= 1e-9 or t > best_t or (t == best_t and e >= best_e):
        return -1.0, 0.0
    lam = (wx * dy - wy * dx) / denom
    if lam < 0.0 or lam > 1.0:
        return -1.0, 0.0
    return t, lam


@numba.njit(cache=True, nogil=True, inline="always")
def _next_cell(
    i: int, t: float, step: int, dt: float, n: int, best_t: float
) -> tuple[int, float, bool]:
    """A grid walk's step across its next grid line on one axis (at ray parameter ``t``, cell
    ``i`` of ``n`` on that axis): the next cell and crossing, and whether to go on (not when
    the nearest hit, at ``best_t``, is before the line, nor past the grid's last cell)."""
    if best_t < t - GRID_STOP_M:
        return i, t, False
    i += step
    if i < 0 or i >= n:
        return i, t, False
    return i, t + dt, True


@numba.njit(cache=True, nogil=True, inline="always")
def _out_of_box(
    t_out: float,
    i_a: int,
    n_a: int,
    step_a: int,
    dt_a: float,
    i_b: int,
    n_b: int,
    step_b: int,
    t_b: float,
    dt_b: float,
    cam_b: float,
    d_b: float,
    grid_b0: float,
) -> tuple[int, float, int, float]:
    """A grid walk's state where its ray leaves a box of cells, at ``t_out``, across the box's
    side on axis a (``n_a`` grid lines in from the start cell ``i_a``): the cell and next
    crossing on axis a, then on axis b. Its cell on axis b is the floor of the ray's point
    there, kept within the box (``n_b`` lines at most); a rounding that puts it in the
    neighbouring cell puts it where the ray passes within the edges' pad of the cells' corner."""
    i_a += (n_a + 1) * step_a
    t_a = t_out + dt_a
    m = (math.floor((cam_b + t_out * d_b - grid_b0) / GRID_CELL_M) - i_b) * step_b
    m = min(max(m, 0), n_b)
    if m > 0:
        i_b += m * step_b
        t_b += m * dt_b
    return i_a, t_a, i_b, t_b


@numba.njit(cache=True, nogil=True)
def _render_kernel(
    cam_x: float,
    cam_y: float,
    cos_h: float,
    sin_h: float,
    cam_h: float,
    ceil_h: float,
    max_depth: float,
    xs: np.ndarray,
    ys: np.ndarray,
    edges: np.ndarray,
    texture_u: np.ndarray,
    surfaces: np.ndarray,
    n_static: int,
    use_grid: bool,
    grid_x0: float,
    grid_y0: float,
    grid_nx: int,
    grid_ny: int,
    cell_start: np.ndarray,
    cell_edges: np.ndarray,
    colours: np.ndarray,
    texture_ids: np.ndarray,
    texel: np.ndarray,
    contrast: np.ndarray,
    textures: np.ndarray,
    light: np.ndarray,
    ambient: float,
    plane_colours: np.ndarray,
    want_rgb: bool,
    rgb: np.ndarray,
    depth: np.ndarray,
    normal: np.ndarray,
) -> None:  # pragma: no cover - compiled
    n_rows, n_cols = depth.shape
    n_edges = edges.shape[0]
    # Divisions hoisted out of the pixel loops (the same values, so the same frame): each
    # surface's texels per metre, and each row's floor or ceiling z-depth.
    inv_texel = 1.0 / texel
    planes = np.empty(n_rows, np.float64)
    for i in range(n_rows):
        if ys[i] > 0.0:
            planes[i] = cam_h / ys[i]
        elif ys[i] < 0.0:
            planes[i] = (ceil_h - cam_h) / (-ys[i])
        else:
            planes[i] = np.inf
    # With the grid (a large world, the camera inside the grid's box), the frame lists the
    # static edges of the cells in view up to NEAR_DEPTH_M: the near box, the cells of the
    # bounding box of the camera and the two ends of its field of view at that depth.
    cell_x = (cam_x - grid_x0) / GRID_CELL_M
    cell_y = (cam_y - grid_y0) / GRID_CELL_M
    walk = use_grid and n_static > 0 and 0.0 <= cell_x < grid_nx and 0.0 <= cell_y < grid_ny
    start_ix = math.floor(cell_x) if walk else 0
    start_iy = math.floor(cell_y) if walk else 0
    near_x = (
        cam_x + NEAR_DEPTH_M * (cos_h + xs[0] * sin_h),
        cam_x + NEAR_DEPTH_M * (cos_h + xs[n_cols - 1] * sin_h),
    )
    near_y = (
        cam_y + NEAR_DEPTH_M * (sin_h - xs[0] * cos_h),
        cam_y + NEAR_DEPTH_M * (sin_h - xs[n_cols - 1] * cos_h),
    )
    lx0 = max(0, min(start_ix, math.floor((min(near_x) - grid_x0) / GRID_CELL_M)))
    lx1 = min(grid_nx - 1, max(start_ix, math.floor((max(near_x) - grid_x0) / GRID_CELL_M)))
    ly0 = max(0, min(start_iy, math.floor((min(near_y) - grid_y0) / GRID_CELL_M)))
    ly1 = min(grid_ny - 1, max(start_iy, math.floor((max(near_y) - grid_y0) / GRID_CELL_M)))
    # a hit this far inside the near box is the nearest (the ray's way to it crosses near
    # cells only), with more margin than the walk's stop
    box_x0 = grid_x0 + lx0 * GRID_CELL_M + 4 * GRID_STOP_M
    box_x1 = grid_x0 + (lx1 + 1) * GRID_CELL_M - 4 * GRID_STOP_M
    box_y0 = grid_y0 + ly0 * GRID_CELL_M + 4 * GRID_STOP_M
    box_y1 = grid_y0 + (ly1 + 1) * GRID_CELL_M - 4 * GRID_STOP_M
    # The listed edges: the near box's static edges (each once; two opposite quadrants' rows
    # hold every edge of a cell) or, without the grid, every static edge; then the moving ones.
    near = n_cols  # the mark of a static edge listed near the camera, above every column
    tested = np.full(n_static if walk else 0, -1, np.int64)  # or the column that last tested it
    candidates = np.empty(n_edges, np.int64)  # each edge at most once
    n_candidates = 0
    if walk:
        for iy in range(ly0, ly1 + 1):
            for q in (0, N_QUADRANTS - 1):
                # the box's cells of grid row iy are consecutive rows of the lists: one run
                c = q * (grid_nx * grid_ny + 1) + iy * grid_nx
                for k in range(cell_start[c + lx0], cell_start[c + lx1 + 1]):
                    e = cell_edges[k]
                    if tested[e] != near:
                        tested[e] = near
                        candidates[n_candidates] = e
                        n_candidates += 1
    for e in range(n_static if walk else 0, n_edges):
        candidates[n_candidates] = e
        n_candidates += 1
    # Each listed edge is tested only for the columns it can meet: a static edge whose outer
    # face looks away from the camera is dropped, as are edges wholly behind the camera, left
    # of the leftmost ray or right of the rightmost (three half-planes through the camera),
    # and an edge in front of it is listed for the columns between its ends' image slopes
    # only. 1e-7 of margin keeps every edge a ray could hit.
    x_lo = xs[0]
    x_hi = xs[n_cols - 1]
    first = np.empty(n_candidates, np.int64)
    last = np.empty(n_candidates, np.int64)
    counts = np.zeros(n_cols + 1, np.int64)
    for i in range(n_candidates):
        e = candidates[i]
        first[i] = 0
        last[i] = -1
        wx0 = edges[e, 0] - cam_x
        wy0 = edges[e, 1] - cam_y
        wx1 = edges[e, 2] - cam_x
        wy1 = edges[e, 3] - cam_y
        if e < n_static and (wx1 - wx0) * wy0 - (wy1 - wy0) * wx0 < -BACK_FACE_MARGIN:
            continue
        z0 = wx0 * cos_h + wy0 * sin_h
        z1 = wx1 * cos_h + wy1 * sin_h
        if z0 < -1e-7 and z1 < -1e-7:
            continue
        r0 = wx0 * sin_h - wy0 * cos_h
        r1 = wx1 * sin_h - wy1 * cos_h
        if r0 - x_lo * z0 < -1e-7 and r1 - x_lo * z1 < -1e-7:
            continue
        if r0 - x_hi * z0 > 1e-7 and r1 - x_hi * z1 > 1e-7:
            continue
        j0 = 0
        j1 = n_cols - 1
        if z0 > 1e-6 and z1 > 1e-6:  # wholly in front: the columns between its ends' slopes
            s0 = r0 / z0
            s1 = r1 / z1
            j0 = _count_below(xs, min(s0, s1) - 1e-7, False)
            j1 = _count_below(xs, max(s0, s1) + 1e-7, True) - 1
        first[i] = j0
        last[i] = j1
        for j in range(j0, j1 + 1):
            counts[j + 1] += 1
    for j in range(n_cols):
        counts[j + 1] += counts[j]
    listed = np.empty(counts[n_cols], np.int64)
    fill = counts[:n_cols].copy()
    for i in range(n_candidates):
        for j in range(first[i], last[i] + 1):
            listed[fill[j]] = candidates[i]
            fill[j] += 1
    # Each column's nearest hit: its z-depth, edge (-1: none) and where along the edge. The
    # search runs in passes over the columns (the listed edges, then the walks of the columns
    # that need one, then the colours), each a short loop (measured faster than one loop
    # doing all three per column).
    col_z = np.empty(n_cols, np.float64)
    col_e = np.empty(n_cols, np.int64)
    col_lam = np.empty(n_cols, np.float64)
    open_cols = np.empty(n_cols, np.int64)  # the columns that walk
    n_open = 0
    for j in range(n_cols):
        # Ray direction d = forward + x * right, so the hit parameter t is the z-depth.
        dx = cos_h + xs[j] * sin_h
        dy = sin_h - xs[j] * cos_h
        best_t = np.inf
        best_e = -1
        best_lam = 0.0
        for k in range(counts[j], counts[j + 1]):
            e = listed[k]
            t, lam = _nearer_hit(edges, e, cam_x, cam_y, dx, dy, best_t, best_e, e < n_static)
            if t <= 0.0:
                continue
            best_t = t
            best_e = e
            best_lam = lam
        # The column's hit is the nearest, ties going to the lower edge index, whatever the
        # order the edges were tested in; so the frame is the same bit for bit either way.
        col_z[j] = best_t
        col_e[j] = best_e
        col_lam[j] = best_lam
        if walk and best_t < np.inf:
            hx = cam_x + best_t * dx
            hy = cam_y + best_t * dy
            go = not (box_x0 < hx < box_x1 and box_y0 < hy < box_y1)
        else:
            go = walk
        if go:
            open_cols[n_open] = j
            n_open += 1
    for o in range(n_open):
        # Walk the grid cells the ray crosses after the near box, nearest first, until its
        # nearest hit is before the next cell: the DDA's state where it leaves the box.
        j = open_cols[o]
        dx = cos_h + xs[j] * sin_h
        dy = sin_h - xs[j] * cos_h
        best_t = col_z[j]
        best_e = col_e[j]
        best_lam = col_lam[j]
        ix = start_ix
        iy = start_iy
        step_x = 1 if dx > 0.0 else -1
        step_y = 1 if dy > 0.0 else -1
        t_x, dt_x = _grid_crossings(dx, ix, grid_x0, cam_x)
        t_y, dt_y = _grid_crossings(dy, iy, grid_y0, cam_y)
        n_x = lx1 - ix if dx > 0.0 else ix - lx0  # grid lines it crosses in the box
        n_y = ly1 - iy if dy > 0.0 else iy - ly0
        out_x = t_x + n_x * dt_x if n_x > 0 else t_x
        out_y = t_y + n_y * dt_y if n_y > 0 else t_y
        go = best_t >= min(out_x, out_y) - GRID_STOP_M
        if go and out_x < out_y:
            ix, t_x, iy, t_y = _out_of_box(
                out_x, ix, n_x, step_x, dt_x, iy, n_y, step_y, t_y, dt_y, cam_y, dy, grid_y0
            )
        elif go:
            iy, t_y, ix, t_x = _out_of_box(
                out_y, iy, n_y, step_y, dt_y, ix, n_x, step_x, t_x, dt_x, cam_x, dx, grid_x0
            )
        go = go and 0 <= ix < grid_nx and 0 <= iy < grid_ny
        rows = ((1 if dx > 0.0 else 0) + (2 if dy > 0.0 else 0)) * (grid_nx * grid_ny + 1)
        while go:
            c = rows + iy * grid_nx + ix
            for k in range(cell_start[c], cell_start[c + 1]):
                e = cell_edges[k]
                if tested[e] >= j:  # listed near the camera, or a long wall seen before
                    continue
                tested[e] = j
                t, lam = _nearer_hit(edges, e, cam_x, cam_y, dx, dy, best_t, best_e, True)
                if t > 0.0:
                    best_t = t
                    best_e = e
                    best_lam = lam
            if t_x < t_y:
                ix, t_x, go = _next_cell(ix, t_x, step_x, dt_x, grid_nx, best_t)
            else:
                iy, t_y, go = _next_cell(iy, t_y, step_y, dt_y, grid_ny, best_t)
        col_z[j] = best_t
        col_e[j] = best_e
        col_lam[j] = best_lam
    # each column's wall: camera-frame normal (x, z) and colours
    col_nx = np.empty(n_cols, np.float64)
    col_nz = np.empty(n_cols, np.float64)
    lut = np.empty((TEXTURE_SIZE, 3), np.uint8)  # a wall column's colour per texel row
    for j in range(n_cols):
        dx = cos_h + xs[j] * sin_h
        dy = sin_h - xs[j] * cos_h
        wall_z = col_z[j]
        best_e = col_e[j]
        ncx = 0.0
        ncz = -1.0
        wall_light = ambient
        tu = 0.0
        surface = 2
        if best_e >= 0:
            ex = edges[best_e, 2] - edges[best_e, 0]
            ey = edges[best_e, 3] - edges[best_e, 1]
            inv_len = 1.0 / math.sqrt(ex * ex + ey * ey)
            nx = ey * inv_len
            ny = -ex * inv_len
            if nx * dx + ny * dy > 0.0:  # face the camera
                nx = -nx
                ny = -ny
            ncx = nx * sin_h - ny * cos_h
            ncz = nx * cos_h + ny * sin_h
            wall_light = ambient + (1.0 - ambient) * max(0.0, -(nx * light[0] + ny * light[1]))
            tu = texture_u[best_e, 0] + texture_u[best_e, 1] * col_lam[j]
            surface = surfaces[best_e]
        col_nx[j] = ncx
        col_nz[j] = ncz
        if not want_rgb:
            continue
        # The column's colours: the ceiling's rows above its wall, the wall's, the floor's
        # below (a row sees the wall where its plane is no nearer; the ceiling's planes grow
        # towards the horizon and the floor's shrink below it, so the wall's rows are one
        # band). The floor and ceiling read the scene's colour per texel.
        top = 0
        while top < n_rows and ys[top] < 0.0 and wall_z > planes[top]:
            top += 1
        bottom = n_rows
        while bottom > top and ys[bottom - 1] > 0.0 and wall_z > planes[bottom - 1]:
            bottom -= 1
        _shade_plane(
            rgb, j, 0, top, CEILING, cam_x, cam_y, dx, dy, planes, inv_texel, plane_colours
        )
        _shade_plane(
            rgb, j, bottom, n_rows, FLOOR, cam_x, cam_y, dx, dy, planes, inv_texel, plane_colours
        )
        if bottom <= top:
            continue
        # The wall's rows fall on texels from its top row's down to its bottom row's, one
        # texel column: when they are fewer than its rows, each texel's colour is made once.
        wall_texture = texture_ids[surface]
        wall_inv = inv_texel[surface]
        wall_u = math.floor(tu * wall_inv) & TEXEL_MASK
        wall_c = contrast[surface]
        v_top = math.floor((cam_h - ys[top] * wall_z) * wall_inv)
        v_bottom = math.floor((cam_h - ys[bottom - 1] * wall_z) * wall_inv)
        n_texels = min(v_top - v_bottom + 1, TEXTURE_SIZE)
        if 0 < n_texels < bottom - top:
            for raw in range(v_bottom, v_bottom + n_texels):
                v = raw & TEXEL_MASK
                lut[v] = _texel_colour(
                    colours, surface, wall_c, textures[wall_texture, v, wall_u], wall_light
                )
            for i in range(top, bottom):
                v = math.floor((cam_h - ys[i] * wall_z) * wall_inv) & TEXEL_MASK
                rgb[i, j, 0] = lut[v, 0]
                rgb[i, j, 1] = lut[v, 1]
                rgb[i, j, 2] = lut[v, 2]
        else:
            for i in range(top, bottom):
                v = math.floor((cam_h - ys[i] * wall_z) * wall_inv) & TEXEL_MASK
                rgb[i, j, 0], rgb[i, j, 1], rgb[i, j, 2] = _texel_colour(
                    colours, surface, wall_c, textures[wall_texture, v, wall_u], wall_light
                )
    # Then depth and normals, row by row (the buffers' order): a pixel sees its column's wall
    # where the row's floor or ceiling plane is no nearer.
    for i in range(n_rows):
        plane_z = planes[i]
        plane_d = min(plane_z, max_depth)
        plane_ny = -1.0 if ys[i] > 0.0 else 1.0  # the floor faces up: -y in camera axes
        for j in range(n_cols):
            wall_z = col_z[j]
            if wall_z <= plane_z:
                depth[i, j] = min(wall_z, max_depth)
                normal[i, j, 0] = col_nx[j]
                normal[i, j, 1] = 0.0
                normal[i, j, 2] = col_nz[j]
            else:
                depth[i, j] = plane_d
                normal[i, j, 0] = 0.0
                normal[i, j, 1] = plane_ny
                normal[i, j, 2] = 0.0


def render_world(world: World, pose: np.ndarray, spec: CameraSpec | None = None) -> Frame:
    """One-off convenience render (copies the buffers). Hot loops should keep a Camera."""
    frame = Camera(spec).render(Scene(world), pose)
    return Frame(frame.rgb.copy(), frame.depth.copy(), frame.normal.copy())
