import numpy as np
import pytest

from rlnav.sim.camera import NYU_KINECT_HFOV_DEG, Camera, CameraSpec, Scene, render_world
from rlnav.sim.physics import Simulator
from rlnav.world import generate_world, known_families, load_family

from .conftest import free_poses


def test_default_camera_is_64x80_with_kinect_fov() -> None:
    spec = CameraSpec()
    assert (spec.height, spec.width) == (64, 80)
    assert pytest.approx(63.3, abs=0.1) == NYU_KINECT_HFOV_DEG
    assert spec.intrinsics[0, 0] == pytest.approx(40 / np.tan(np.deg2rad(NYU_KINECT_HFOV_DEG) / 2))


@pytest.mark.parametrize("family", ["corridor", "office", "clutter", "building"])
def test_depth_equals_pymunk_segment_query(family) -> None:
    """Each column's centre-row depth is the z-depth of pymunk's own ray hit (1e-4 m): in a
    building too, where the camera tests only the edges in view (a culled edge would show)."""
    spec = CameraSpec(height=64, width=80)
    cam = Camera(spec)
    xs, _ = spec.ray_slopes()
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(3):
        world = generate_world(load_family(family), seed)
        sim, scene = Simulator(world), Scene(world)
        for pose in free_poses(world, 5, rng):
            depth = cam.render(scene, pose).depth[spec.height // 2]
            c, s = np.cos(pose[2]), np.sin(pose[2])
            for j in range(spec.width):
                d = np.array([c + xs[j] * s, s - xs[j] * c])  # forward + x * right
                norm = np.linalg.norm(d)
                dist = sim.ray_distance(pose[:2], d / norm)
                assert dist is not None
                z = dist / norm  # the forward component of d is 1
                if z < spec.max_depth_m - 1e-3:
                    assert depth[j] == pytest.approx(z, abs=1e-4), (seed, pose, j)
                    checked += 1
    assert checked > 500


@pytest.mark.parametrize("family", known_families())
def test_normals_are_unit_floor_up_walls_face_camera(family) -> None:
    spec = CameraSpec(height=48, width=64)
    cam = Camera(spec)
    xs, ys = spec.ray_slopes()
    rays = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None], 1.0), axis=-1)
    rng = np.random.default_rng(1)
    world = generate_world(load_family(family), 2)
    scene = Scene(world)
    n_floor = n_wall = 0
    for pose in free_poses(world, 6, rng):
        f = cam.render(scene, pose)
        np.testing.assert_allclose(np.linalg.norm(f.normal, axis=-1), 1.0, atol=1e-5)
        floor = (ys[:, None] > 0) & np.isclose(
            f.depth, spec.mount_height_m / ys[:, None] * np.ones_like(f.depth)
        )
        assert (f.normal[floor] == np.array([0.0, -1.0, 0.0], np.float32)).all()
        walls = np.abs(f.normal[..., 1]) < 0.5
        n_floor, n_wall = n_floor + int(floor.sum()), n_wall + int(walls.sum())
        facing = (f.normal[walls] * rays[walls]).sum(-1)
        assert (facing < 0).all()  # every wall normal points back towards the camera
        assert np.abs(f.normal[walls][:, 1]).max() == 0.0  # walls are vertical
    assert n_floor > 0 and n_wall > 0


def test_a_wall_straight_ahead_has_constant_depth_along_the_row() -> None:
    """A frontal wall has equal z-depth in every column (z-depth, not ray length)."""
    world = generate_world(load_family("corridor"), 0)
    end = world.route.points[-1]
    heading = world.route.heading_at(world.route.length)
    pose = np.array([end[0], end[1], heading])  # 0.8 m before the end wall, facing it
    f = render_world(world, pose, CameraSpec(height=64, width=80, hfov_deg=40))
    row = f.depth[32]
    assert row.std() < 1e-4
    assert row.mean() == pytest.approx(0.8, abs=0.02)  # END_MARGIN_M


@pytest.mark.parametrize("family", ["corridor", "office", "clutter"])
def test_mirrored_world_gives_mirrored_image(family) -> None:
    world = generate_world(load_family(family), 5)
    pose = free_poses(world, 1, np.random.default_rng(3))[0]
    # Move the world so the robot sits at the origin facing +x; then mirror about x.
    c, s = np.cos(-pose[2]), np.sin(-pose[2])
    rot = np.array([[c, -s], [s, c]])
    local = world.transformed(rot, -rot @ pose[:2])
    origin = np.zeros(3)
    a = render_world(local, origin)
    b = render_world(local.mirrored(), origin)
    np.testing.assert_allclose(b.depth, a.depth[:, ::-1], atol=1e-4)
    np.testing.assert_allclose(b.normal, a.normal[:, ::-1] * np.array([-1.0, 1.0, 1.0]), atol=1e-4)
    same = (b.rgb == a.rgb[:, ::-1]).all(-1)
    assert same.mean() > 0.99
    assert np.abs(b.rgb.astype(int) - a.rgb[:, ::-1].astype(int)).mean() < 1.0


def test_textureless_has_flat_walls_and_textured_differs() -> None:
    config = load_family("corridor")
    textured, plain = generate_world(config, 4), generate_world(config, 4, textured=False)
    pose = textured.start_pose()
    a, b = render_world(textured, pose), render_world(plain, pose)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert not np.array_equal(a.rgb, b.rgb)
    # with no texture, pixels of one wall column differ only by nothing: lighting is per face
    col = b.rgb[:, 0]
    wall_rows = np.abs(b.normal[:, 0, 1]) < 0.5
    assert len(np.unique(col[wall_rows], axis=0)) == 1


def test_appearance_is_randomised_per_world() -> None:
    config = load_family("office")
    colours = [generate_world(config, s).appearance.colours for s in range(4)]
    assert len({c.tobytes() for c in colours}) == 4


def test_configurable_size_and_fov() -> None:
    world = generate_world(load_family("clutter"), 1)
    pose = world.start_pose()
    wide = render_world(world, pose, CameraSpec(height=30, width=50, hfov_deg=90))
    narrow = render_world(world, pose, CameraSpec(height=30, width=50, hfov_deg=30))
    assert wide.rgb.shape == (30, 50, 3) and wide.depth.dtype == np.float32
    assert wide.normal.dtype == np.float32 and wide.rgb.dtype == np.uint8
    # the centre column sees the same point whatever the fov
    assert wide.depth[15, 25] == pytest.approx(narrow.depth[15, 25], rel=0.05)
    with pytest.raises(ValueError, match="fov"):
        CameraSpec(hfov_deg=200)
    world = generate_world(load_family("corridor"), 0)
    with pytest.raises(ValueError, match="between the floor and the world's ceiling"):
        Camera(CameraSpec(mount_height_m=world.ceiling_height + 0.1)).render(
            Scene(world), world.start_pose()
        )


def test_column_ranges_are_numpy_searchsorted() -> None:
    """The kernel's column range of an edge (``_count_below``, from the slopes' uniform step)
    is numpy's ``searchsorted`` left and right for any value: at, between, before and after
    the ray slopes, and for slopes that are not uniform (where the step only starts the
    search)."""
    from rlnav.sim.camera import _count_below

    rng = np.random.default_rng(0)
    for xs in (
        CameraSpec(height=64, width=80).ray_slopes()[0],
        CameraSpec(height=7, width=1).ray_slopes()[0],
        np.sort(rng.normal(size=13)),
    ):
        values = np.concatenate(
            [xs, np.nextafter(xs, -np.inf), np.nextafter(xs, np.inf), rng.uniform(-3, 3, 200)]
        )
        for v in values:
            assert _count_below(xs, v, False) == np.searchsorted(xs, v)
            assert _count_below(xs, v, True) == np.searchsorted(xs, v, side="right")


@pytest.mark.parametrize("family", known_families())
def test_the_grid_walk_gives_the_frames_testing_every_edge_gives(family, monkeypatch) -> None:
    """Large worlds find a column's static edges by walking the grid cells its ray crosses;
    the frame is the one the in-view listing of every edge gives, bit for bit: from free
    poses, from anywhere in (and around) the world's box, from grid corners along grid lines
    (where the walk steps through a corner), with moving obstacles at random times."""
    import rlnav.sim.camera as camera

    rng = np.random.default_rng(1)
    cam = Camera(CameraSpec(height=24, width=40))
    compared = 0
    for seed in range(2):
        world = generate_world(load_family(family), 20 + seed)
        scene = Scene(world)
        lo, hi = world.edges.reshape(-1, 2).min(0) - 1, world.edges.reshape(-1, 2).max(0) + 1
        poses = list(free_poses(world, 10, rng))
        poses += [np.array([*rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]) for _ in range(10)]
        corner = scene.grid_origin + camera.GRID_CELL_M * np.round(rng.uniform(1, 4, size=2))
        poses += [np.array([*corner, k * np.pi / 4]) for k in range(8)]
        for pose in poses:
            scene.set_time(float(rng.uniform(0, 20)))
            frames = []
            for threshold in (0, 10**9):  # walk every world's grid; walk none
                monkeypatch.setattr(camera, "WALK_MIN_EDGES", threshold)
                frame = cam.render(scene, pose)
                frames.append((frame.rgb.copy(), frame.depth.copy(), frame.normal.copy()))
            for walked, listed in zip(*frames, strict=True):
                np.testing.assert_array_equal(walked, listed)
            compared += 1
    assert compared == 56


def test_grid_cells_list_for_a_ray_quadrant_the_outer_faces_it_can_meet() -> None:
    """A cell lists, for the rays of each quadrant, the edges of a counter-clockwise polygon
    whose outward normal such a ray goes against (d . n < 0): two of an axis-aligned box's four,
    and every edge of a turned box, as the normals' dot products say."""
    from rlnav.sim.camera import _grid_lists
    from rlnav.world.world import box

    for polygon, axis_aligned in (
        (box((0.5, 0.5), (0.25, 0.25)), True),
        (box((0.5, 0.5), (0.2, 0.3), 0.4), False),
    ):
        edges = np.concatenate([polygon, np.roll(polygon, -1, axis=0)], axis=1)
        starts, listed = _grid_lists(edges, 0.0, 0.0, 1, 1)
        normals = np.stack([edges[:, 3] - edges[:, 1], edges[:, 0] - edges[:, 2]], axis=1)
        for q in range(4):
            d = np.array([1.0 if q & 1 else -1.0, 0.5 if q & 2 else -0.5])  # inside quadrant q
            row = q * 2  # a grid of one cell: 2 row starts per quadrant
            got = sorted(listed[starts[row] : starts[row + 1]].tolist())
            facing = sorted(np.flatnonzero(normals @ d < 0).tolist())
            assert len(facing) == 2
            # a turned edge faces rays of more than one quadrant: listed for all of them
            assert got == (facing if axis_aligned else [0, 1, 2, 3])


def test_a_moving_obstacle_is_seen_whichever_way_round_its_polygon_goes() -> None:
    """Static polygons are counter-clockwise and meet rays on their outer faces only; a moving
    obstacle may come either way round (a mirrored world's are clockwise) and is seen from
    both: the same depth with its polygon in either order, nearer than the wall behind it."""
    from dataclasses import replace

    from rlnav.world.world import MovingObstacle, box

    world = generate_world(load_family("corridor"), 3)
    pose = world.start_pose()
    ahead = pose[:2] + 1.0 * np.array([np.cos(pose[2]), np.sin(pose[2])])
    spec = CameraSpec(height=16, width=20)
    bare = Camera(spec).render(Scene(world), pose).depth.copy()
    depths = []
    for shape in (box((0.0, 0.0), (0.2, 0.2)), box((0.0, 0.0), (0.2, 0.2))[::-1].copy()):
        obstacle = MovingObstacle(shape=shape, start=ahead, end=ahead, speed=0.0, phase=0.0)
        moved = replace(world, moving=(obstacle,))
        depths.append(Camera(spec).render(Scene(moved), pose).depth.copy())
    np.testing.assert_allclose(depths[0], depths[1], rtol=0, atol=1e-9)
    mid = spec.height // 2
    assert depths[0][mid, spec.width // 2] == pytest.approx(0.8, abs=0.05)  # its near face
    assert depths[0][mid, spec.width // 2] < bare[mid, spec.width // 2] - 0.5


def _reference_frame(scene: Scene, spec: CameraSpec, pose: np.ndarray, t: float):
    """The camera model written pixel by pixel in plain Python floats: every edge tested for
    every column (the nearest hit, ties to the lower index), then each pixel the wall or the
    floor / ceiling plane, whichever is nearer, shaded from its own texel. No culling, grid,
    bands or per-texel tables: what the kernel computes once per frame, column or scene has
    to give these values."""
    import math

    from rlnav.sim.camera import TEXEL_MASK
    from rlnav.world.appearance import CEILING, FLOOR

    world, app = scene.world, scene.world.appearance
    scene.set_time(t)
    xs, ys = spec.ray_slopes()
    h, w = spec.height, spec.width
    rgb, depth, normal = np.zeros((h, w, 3), np.uint8), np.zeros((h, w)), np.zeros((h, w, 3))
    cx, cy, cos_h, sin_h = float(pose[0]), float(pose[1]), math.cos(pose[2]), math.sin(pose[2])
    cam_h, ceil_h, amb = spec.mount_height_m, world.ceiling_height, app.ambient
    light = [float(v) for v in app.light]

    def colour(surface: int, u: int, v: int, lit: float) -> list[int]:
        c = float(app.contrast[surface])
        tex = float(app.textures[app.texture_ids[surface], v, u])
        gain = ((1.0 - c) + c * tex) * lit * 255.0
        return [
            int(min(255.0, max(0.0, float(app.colours[surface, k]) * gain)) + 0.5) for k in range(3)
        ]

    for j in range(w):
        dx, dy = cos_h + float(xs[j]) * sin_h, sin_h - float(xs[j]) * cos_h
        best_t, best_e, best_lam = math.inf, -1, 0.0
        for e, (ax, ay, bx, by) in enumerate(scene.edges.tolist()):
            ex, ey = bx - ax, by - ay
            denom = dx * ey - dy * ex
            if denom == 0.0:
                continue
            wx, wy = ax - cx, ay - cy
            t_hit = (wx * ey - wy * ex) / denom
            lam = (wx * dy - wy * dx) / denom
            if t_hit > 1e-9 and 0.0 <= lam <= 1.0 and t_hit < best_t:
                best_t, best_e, best_lam = t_hit, e, lam
        ncx, ncz, lit, tu, surface = 0.0, -1.0, amb, 0.0, 2
        if best_e >= 0:
            ax, ay, bx, by = scene.edges[best_e].tolist()
            inv_len = 1.0 / math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            nx, ny = (by - ay) * inv_len, -(bx - ax) * inv_len
            if nx * dx + ny * dy > 0.0:
                nx, ny = -nx, -ny
            ncx, ncz = nx * sin_h - ny * cos_h, nx * cos_h + ny * sin_h
            lit = amb + (1.0 - amb) * max(0.0, -(nx * light[0] + ny * light[1]))
            tu = float(scene.texture_u[best_e, 0]) + float(scene.texture_u[best_e, 1]) * best_lam
            surface = int(scene.surfaces[best_e])
        for i in range(h):
            y = float(ys[i])
            plane_z = cam_h / y if y > 0.0 else (ceil_h - cam_h) / -y if y < 0.0 else math.inf
            if best_t <= plane_z:
                inv = 1.0 / float(app.texel_size[surface])
                depth[i, j] = min(best_t, spec.max_depth_m)
                normal[i, j] = (ncx, 0.0, ncz)
                u = math.floor(tu * inv) & TEXEL_MASK
                v = math.floor((cam_h - y * best_t) * inv) & TEXEL_MASK
                rgb[i, j] = colour(surface, u, v, lit)
            else:
                plane = FLOOR if y > 0.0 else CEILING
                up = -light[2] if plane == FLOOR else light[2]
                inv = 1.0 / float(app.texel_size[plane])
                depth[i, j] = min(plane_z, spec.max_depth_m)
                normal[i, j] = (0.0, -1.0 if y > 0.0 else 1.0, 0.0)
                u = math.floor((cx + plane_z * dx) * inv) & TEXEL_MASK
                v = math.floor((cy + plane_z * dy) * inv) & TEXEL_MASK
                rgb[i, j] = colour(plane, u, v, amb + (1.0 - amb) * max(0.0, up))
    return rgb, depth.astype(np.float32), normal.astype(np.float32)


@pytest.mark.parametrize("family", known_families())
def test_frames_equal_the_camera_model_written_pixel_by_pixel(family) -> None:
    """The kernel's frame is the per-pixel model's bit for bit (RGB, depth, normals), at an
    even height and at an odd one (whose middle row is the horizon), textured and
    textureless, with moving obstacles at random times."""
    rng = np.random.default_rng(3)
    compared = 0
    for spec in (CameraSpec(height=10, width=14), CameraSpec(height=9, width=11, hfov_deg=100)):
        cam = Camera(spec)
        for seed, textured in ((4, True), (5, False)):
            world = generate_world(load_family(family), seed, textured=textured)
            scene = Scene(world)
            for pose in free_poses(world, 3, rng):
                t = float(rng.uniform(0, 20))
                scene.set_time(t)
                frame = cam.render(scene, pose)
                want = _reference_frame(scene, spec, pose, t)
                for got, expected in zip((frame.rgb, frame.depth, frame.normal), want, strict=True):
                    np.testing.assert_array_equal(got, expected)
                compared += 1
    assert compared == 12
