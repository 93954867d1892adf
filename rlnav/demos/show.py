"""One demo episode as a picture (``rlnav data show DEMOS``).

LeRobot's ``lerobot-dataset-viz`` plots the camera, ``action`` and ``next.*`` of a dataset, and
``observation.state`` where there is one; rlnav's demos keep the goal as ``observation.goal``
and the privileged pose as ``pose`` (out of what a policy reads), so it shows neither. This
figure shows an episode as rlnav recorded it: the flight drawn on its world from above, coloured
by the expert's primitive; the goal's distance and bearing; the expert's label beside the
primitive flown (they differ in DAgger's episodes); and camera frames along the way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlnav.data.format import DatasetError
from rlnav.demos.schema import check_demos
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.viz import save_figure
from rlnav.world.config import load_family
from rlnav.world.families import generate_world

COLUMNS = (
    "observation.images.rgb", "observation.goal", "action", "flown_action", "next.reward",
    "next.success", "pose", "world_seed", "start_seed", "episode_index", "frame_index",
)
FRAMES_SHOWN = 8
# left turn, left forward, straight, right forward, right turn
PRIMITIVE_COLOURS = ("tab:blue", "tab:cyan", "black", "tab:orange", "tab:red")


@dataclass(frozen=True)
class DemoEpisode:
    """One recorded episode: T decisions.

    Attributes:
        rgb: (T, H, W, 3) uint8 camera frames. goal: (T, 2) distance (m), bearing (rad).
        action: (T,) the expert's primitive. flown: (T,) the primitive flown. reward: (T,).
        pose: (T, 3) x, y (m), heading (rad). success: the episode's outcome.
    """

    family: str
    index: int
    world_seed: int
    start_seed: int
    rgb: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    flown: np.ndarray
    reward: np.ndarray
    pose: np.ndarray
    success: bool


def read_episode(root: Path, episode: int) -> DemoEpisode:
    """Episode ``episode`` of the demo dataset at ``root``, after the checks ``rlnav data
    verify`` makes; a DatasetError names a missing episode."""
    import cv2
    import pyarrow.parquet as pq

    root = Path(root)
    spec = check_demos(root)
    if not 0 <= episode < spec.episodes:
        raise DatasetError(
            f"{root}: no episode {episode}; it holds episodes 0 to {spec.episodes - 1}"
        )
    parts = []
    for path in sorted((root / "data").glob("*/*.parquet")):
        wanted = [("episode_index", "=", episode)]
        table = pq.read_table(path, columns=list(COLUMNS), filters=wanted)
        if table.num_rows:
            parts.append(table.to_pydict())
    rows = {k: [v for part in parts for v in part[k]] for k in COLUMNS}
    order = np.argsort(np.asarray(rows["frame_index"]), kind="stable")

    def column(name: str, dtype: type) -> np.ndarray:
        return np.asarray([rows[name][i] for i in order], dtype)

    def decode(image: dict) -> np.ndarray:
        bgr = cv2.imdecode(np.frombuffer(image["bytes"], np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:  # check_demos decoded it already: only a file changed since
            raise DatasetError(f"{root}: an image of episode {episode} cannot be decoded")
        return np.asarray(bgr)[..., ::-1]

    return DemoEpisode(
        family=spec.family,
        index=episode,
        world_seed=int(column("world_seed", np.int64).ravel()[0]),
        start_seed=int(column("start_seed", np.int64).ravel()[0]),
        rgb=np.stack([decode(rows["observation.images.rgb"][i]) for i in order]),
        goal=column("observation.goal", np.float32).reshape(-1, 2),
        action=column("action", np.int64).ravel(),
        flown=column("flown_action", np.int64).ravel(),
        reward=column("next.reward", np.float32).ravel(),
        pose=column("pose", np.float32).reshape(-1, 3),
        success=bool(column("next.success", bool).ravel()[-1]),
    )


def episode_figure(ep: DemoEpisode, path: Path) -> Path:
    """The figure of ``ep`` written to ``path`` (PNG): the map with the flight, the goal, the
    actions and ``FRAMES_SHOWN`` camera frames evenly spaced over the episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    names = DEFAULT_PRIMITIVES.names
    colours = PRIMITIVE_COLOURS if len(names) == len(PRIMITIVE_COLOURS) else [
        plt.get_cmap("viridis")(k / max(1, len(names) - 1)) for k in range(len(names))
    ]
    steps = np.arange(len(ep.action))
    fig = plt.figure(figsize=(13, 8.5), dpi=100)
    grid = fig.add_gridspec(4, FRAMES_SHOWN, height_ratios=(1, 1, 1, 1.5))
    world_ax = fig.add_subplot(grid[:3, : FRAMES_SHOWN // 2])
    world = generate_world(load_family(ep.family), ep.world_seed)
    for poly in world.obstacles:
        world_ax.add_patch(Polygon(poly, closed=True, color="0.35", lw=0))
    world_ax.plot(*world.route.points.T, color="0.7", lw=1.0, ls="--", label="route")
    xy = ep.pose[:, :2]
    world_ax.plot(xy[:, 0], xy[:, 1], color="0.2", lw=0.8, zorder=2)
    world_ax.scatter(xy[:, 0], xy[:, 1], c=[colours[a] for a in ep.action], s=14, zorder=3)
    world_ax.plot(*xy[0], "s", color="green", ms=7, zorder=4, label="start")
    world_ax.plot(*xy[-1], "o" if ep.success else "X", color="black", ms=8, zorder=4,
                  label="end (success)" if ep.success else "end (failure)")
    world_ax.set_aspect("equal")
    world_ax.autoscale_view()
    world_ax.set_xlabel("x (m)")
    world_ax.set_ylabel("y (m)")
    world_ax.legend(fontsize=7, loc="best")
    world_ax.set_title(
        f"{Path(ep.family).stem} world {ep.world_seed}, start {ep.start_seed}: "
        f"{len(steps)} decisions, {'success' if ep.success else 'failure'}", fontsize=9
    )
    distance = fig.add_subplot(grid[0, FRAMES_SHOWN // 2 :])
    distance.plot(steps, ep.goal[:, 0], color="tab:blue")
    distance.set_ylabel("goal distance (m)", fontsize=8)
    bearing = fig.add_subplot(grid[1, FRAMES_SHOWN // 2 :], sharex=distance)
    bearing.plot(steps, np.degrees(ep.goal[:, 1]), color="tab:orange")
    bearing.axhline(0.0, color="0.8", lw=0.8)
    bearing.set_ylabel("goal bearing (deg, left +)", fontsize=8)
    actions = fig.add_subplot(grid[2, FRAMES_SHOWN // 2 :], sharex=distance)
    actions.step(steps, ep.action, where="mid", color="black", lw=1.4, label="expert's label")
    if (ep.flown != ep.action).any():
        actions.step(steps, ep.flown, where="mid", color="tab:red", lw=1.0, ls="--",
                     label="flown")
    actions.set_yticks(range(len(names)), names, fontsize=7)
    actions.set_ylim(-0.5, len(names) - 0.5)
    actions.invert_yaxis()  # leftmost primitive on top
    actions.set_xlabel("decision", fontsize=8)
    actions.legend(fontsize=7, loc="upper right")
    shown = np.unique(np.linspace(0, len(steps) - 1, FRAMES_SHOWN).round().astype(int))
    for col, t in enumerate(shown):
        ax = fig.add_subplot(grid[3, col])
        ax.imshow(ep.rgb[t])
        ax.set_axis_off()
        ax.set_title(f"{t}: {names[ep.action[t]]}", fontsize=7, color=colours[ep.action[t]])
    fig.tight_layout()
    return save_figure(fig, Path(path))
