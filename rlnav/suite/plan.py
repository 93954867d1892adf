"""A suite resolved into units of work, each with a content-addressed folder.

A unit is one ``rlnav`` command: a dataset collection (``rlnav data collect``), a demo
recording (``rlnav data demos``), a training run (``rlnav train ... --resume``) or, where the
suite has an ``offline`` protocol, the offline evaluation of a supervised run or of the random
baseline on the suite's test frames (``rlnav eval-offline``). Its folder
is named by a hash of everything that decides what it makes: the algo, backbone, seed and the
resolved recipe (the packaged recipe under the suite's ``set``), the hashes of the units it
reads (its datasets, demos and the run it starts from) and rlnav's version. The same settings
give the same folder in every suite and every session, so a finished unit is found, not
redone; other settings give another folder, never a mix.

Units that others read come first (:attr:`Unit.needs`); a unit is finished when its folder
says so (:meth:`Unit.finished`): a run's ``config.json`` has ``finished: true``, a dataset has
every shard, a demo folder exists (recordings rename into place once complete).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rlnav.runs.recipe import set_text
from rlnav.suite.spec import FLY_CHOICES, RunGrid, SuiteSpec, init_source
from rlnav.world.config import ConfigError

HASH_CHARS = 10
# recipe keys the plan sets itself to the folders of other units (their hashes stand in)
PATH_KEYS = frozenset({"train_data", "val_data", "dataset", "init_from"})


def code_version() -> str:
    """The version of rlnav that makes a unit (part of every folder's hash)."""
    import importlib.metadata

    try:
        return importlib.metadata.version("rlnav")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def digest(value: Any) -> str:
    """A short SHA-256 of ``value`` as sorted JSON."""
    text = json.dumps(value, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]


@dataclass(frozen=True)
class Unit:
    """One command of a suite: its kind (``data``, ``demos``, ``train``, ``offline``), a label
    for the progress display, its folder, the ``rlnav`` arguments that make it (``--out`` its
    folder), the folders it reads (made first) and, for runs, the algo, backbone, seed and the
    frames per sample it reads."""

    kind: str
    label: str
    folder: Path
    argv: tuple[str, ...]
    needs: tuple[Path, ...] = ()
    algo: str = ""
    backbone: str = ""
    seed: int = -1
    recipe: str = "-"  # a run's recipe identity less its seed (its table rows pool seeds by it)
    frames: int = 1
    tag: str = ""  # the suite's name for a run's recipe (its label's tag; not in its hash)
    row: str = ""  # an offline unit's: the leaderboard row of the run it evaluates
    fly: str = "best"  # a run's: which of its policies the suite flies (not in its hash)

    @property
    def weights(self) -> Path:
        """What a run's flights load: the run folder (the policy it keeps), or with ``fly:
        last`` its last checkpoint (a BC run's ``checkpoints/last/pretrained_model``)."""
        if self.fly == "last":
            return self.folder / "checkpoints" / "last" / "pretrained_model"
        return self.folder

    def finished(self) -> bool:
        """Whether the folder already holds what the unit makes."""
        if self.kind == "train":
            config = self.folder / "config.json"
            if not config.is_file():
                return False
            try:
                return bool(json.loads(config.read_text()).get("finished"))
            except (OSError, ValueError):
                return False
        if self.kind == "data":
            from rlnav.data.format import DatasetError, complete_shards, read_meta

            try:
                shards = int(read_meta(self.folder).get("shards", -1))
            except (DatasetError, ValueError, TypeError):
                return False  # absent, or not finished: the collection's --resume sees to it
            return complete_shards(self.folder) == list(range(shards))
        if self.kind == "offline":  # eval-offline writes its example frames last
            return (self.folder / "examples_test.png").is_file()
        return (self.folder / "meta" / "info.json").is_file()  # demos


@dataclass(frozen=True)
class Plan:
    """A suite's units in an order where every unit comes after those it reads."""

    spec: SuiteSpec
    work: Path
    units: tuple[Unit, ...]
    flights: tuple[Unit, ...] = ()  # the runs as flown: one per run and ``fly`` (each tagged)

    @property
    def runs(self) -> tuple[Unit, ...]:
        """The training units, one per run folder."""
        return tuple(u for u in self.units if u.kind == "train")

    @property
    def flown(self) -> tuple[Unit, ...]:
        """The policies of runs the suite evaluates (with its references): each run once per
        ``fly`` its entries give it, under that entry's tag."""
        return self.flights or self.runs

    @property
    def offline(self) -> tuple[Unit, ...]:
        """The offline evaluations (the paper's table), after the runs they evaluate."""
        return tuple(u for u in self.units if u.kind == "offline")


def _data_unit(
    work: Path, family: str, split: str, frames: int, seed: int, window: int, map: bool = False
) -> Unit:
    settings: dict[str, Any] = {
        "family": family,
        "split": split,
        "frames": frames,
        "seed": seed,
        "window": window,
        "version": code_version(),
    }
    if map:  # only then: the folders of datasets without the map keep their hashes
        settings["map"] = True
    stem = Path(family).stem
    folder = work / "data" / f"{stem}-{split}-{frames}-{digest(settings)}"
    argv = (
        "data",
        "collect",
        "--family",
        family,
        "--split",
        split,
        "--frames",
        str(frames),
        "--seed",
        str(seed),
        "--window",
        str(window),
        "--out",
        str(folder),
        "--resume",
    ) + (("--map",) if map else ())
    label = f"data {stem} {split} {frames}" + (" +map" if map else "")
    return Unit("data", label, folder, argv)


def _demos_unit(work: Path, demos: dict[str, Any]) -> Unit:
    settings = {**demos, "version": code_version()}
    stem = Path(str(demos["family"])).stem
    folder = work / "demos" / f"{stem}-{demos['episodes']}-{digest(settings)}"
    argv = [
        "data",
        "demos",
        "--family",
        str(demos["family"]),
        "--episodes",
        str(demos["episodes"]),
        "--out",
        str(folder),
    ]
    for key in ("seed", "task", "images"):
        if key in demos:
            value = demos[key]
            argv += [f"--{key}", ",".join(value) if isinstance(value, list) else str(value)]
    if "size" in demos:
        h, w = demos["size"]
        argv += ["--size", f"{h}x{w}"]
    return Unit("demos", f"demos {stem} {demos['episodes']}", folder, tuple(argv))


def resolve(spec: SuiteSpec, work: Path) -> Plan:
    """Every unit of ``spec`` with its folder under ``work`` (see module doc)."""
    from rlnav.algos.registry import get_algo
    from rlnav.suite.spec import check_settings

    work = Path(work)
    units: dict[Path, Unit] = {}
    flights: dict[tuple[Path, str], Unit] = {}  # each run folder's flights, by ``fly``
    trained: dict[tuple[str, str, int], list[Unit]] = {}
    # each flight's leaderboard label and recipe identity
    rows: dict[tuple[Path, str], tuple[str, str]] = {}

    def add(unit: Unit, where: str = "") -> Unit:
        known = units.setdefault(unit.folder, unit)
        if unit.kind != "train":
            return known
        flight = flights.setdefault((unit.folder, unit.fly), unit)
        if flight.tag != unit.tag:
            raise ConfigError(
                f"{where}: {unit.label} is a run another entry makes too, tagged "
                f"{flight.tag or '(no tag)'!r} there and {unit.tag or '(no tag)'!r} here; "
                "tag it the same or not at all"
            )
        other = flights.get((unit.folder, "last" if unit.fly == "best" else "best"))
        if other is not None and other.tag == unit.tag:
            raise ConfigError(
                f"{where}: {unit.label} is flown best and last under one tag "
                f"{unit.tag or '(no tag)'!r}; tag the two entries apart"
            )
        return flight

    # algos others start from come first, so their folders (and hashes) are known
    order = sorted(spec.grids, key=lambda g: 1 if g.init_from else 0)
    for grid in order:
        plugin = get_algo(grid.algo)
        where = grid.where.split(": ")[-1]
        cfg = check_settings(plugin, spec.path, where, grid.settings)
        recipe = dataclasses.asdict(cfg)
        for backbone in grid.backbones:
            for seed in grid.seeds:
                sets, needs, inputs = {"threads": spec.threads, **grid.settings}, [], {}
                for setting_unit in _inputs(work, grid, recipe, backbone):
                    add(setting_unit[1])
                    sets[setting_unit[0]] = str(setting_unit[1].folder)
                    needs.append(setting_unit[1].folder)
                    inputs[setting_unit[0]] = setting_unit[1].folder.name
                if grid.init_from:
                    source = init_source(grid.init_from)
                    parents = [
                        u for u in trained.get((source[0], backbone, seed), [])
                        if u.tag == source[1] and u.fly == "best"
                    ]
                    if len(parents) != 1:
                        raise ConfigError(
                            f"{grid.where}.init_from = {grid.init_from!r}: "
                            + ("no" if not parents else f"{len(parents)}")
                            + f" {grid.init_from} runs of backbone {backbone} seed {seed} here"
                            + (" (tag the recipes apart: init_from: 'ALGO [TAG]')"
                               if len(parents) > 1 else "")
                        )
                    sets["init_from"] = str(parents[0].folder)
                    needs.append(parents[0].folder)
                    inputs["init_from"] = parents[0].folder.name
                identity = {
                    "algo": grid.algo,
                    "backbone": backbone,
                    "seed": seed,
                    "recipe": {k: v for k, v in recipe.items() if k not in PATH_KEYS}
                    | {"threads": sets["threads"]},
                    "inputs": inputs,
                    "version": code_version(),
                }
                folder = work / "runs" / f"{grid.algo}-{backbone}-seed{seed}-{digest(identity)}"
                # the recipe less the seed: a run started from another stands for that run's
                # recipe, not its folder (whose name holds the parent's seed), so that the
                # seeds of one recipe pool into one leaderboard row
                same_recipe = {k: v for k, v in identity.items() if k != "seed"}
                if grid.init_from:
                    same_recipe["inputs"] = {**inputs, "init_from": parents[0].recipe}
                if grid.fly != "best":  # its rows are not the best policy's
                    same_recipe["fly"] = grid.fly
                recipe_id = digest(same_recipe)[:8]
                argv = [
                    "train",
                    "--algo",
                    grid.algo,
                    "--backbone",
                    backbone,
                    "--seed",
                    str(seed),
                    "--out",
                    str(folder),
                    "--resume",
                ]
                for key, value in sets.items():
                    argv += ["--set", f"{key}={set_text(value)}"]
                unit = add(
                    Unit(
                        "train",
                        f"{grid.algo} {backbone} seed {seed}",
                        folder,
                        tuple(argv),
                        tuple(needs),
                        grid.algo,
                        backbone,
                        seed,
                        recipe_id,
                        int(recipe.get("frames", 1)),
                        grid.tag,
                        fly=grid.fly,
                    ),
                    grid.where,
                )
                same = trained.setdefault((grid.algo, backbone, seed), [])
                if unit not in same:  # an included suite's identical run is one run
                    same.append(unit)
                rows.setdefault(
                    (unit.folder, unit.fly),
                    (row_label(grid.algo, backbone, seed, recipe, grid.tag), unit.recipe),
                )
    runs = _ordered([u for u in units.values() if u.kind == "train"])
    made = [u for u in units.values() if u.kind != "train"]
    flown = [f for u in runs for fly in FLY_CHOICES if (f := flights.get((u.folder, fly)))]
    check_comparisons(spec, [rows[(u.folder, u.fly)] for u in flown])
    labels = {f: label for (f, fly), (label, _) in rows.items() if fly == "best"}
    offline = _offline_units(spec, work, runs, labels)
    return Plan(spec, work, tuple(made + runs + offline), tuple(flown))


def row_label(algo: str, backbone: str, seed: int, recipe: dict[str, Any], tag: str) -> str:
    """The leaderboard label a run of this recipe will have (``algo backbone[/mode] [+fusion]
    [tag]``, as :func:`rlnav.eval.run.run_key` makes it from the finished run's record)."""
    from rlnav.eval.run import run_key

    record = {
        "algo": algo,
        "backbone": backbone,
        "seed": seed,
        "recipe": {k: v for k, v in recipe.items() if k != "init_from"},
        "fusion": str(recipe.get("fusion", "none")),
        "frames": int(recipe.get("frames", 1)),
    }
    return dataclasses.replace(run_key(record), tag=tag).label


def check_comparisons(spec: SuiteSpec, labels: list[tuple[str, str]]) -> None:
    """A ConfigError naming the suite file's ``compare[i].a`` or ``.b`` that no policy of the
    suite will be labelled with, before anything runs (the leaderboard would refuse it only
    after the evaluation). ``labels``: (label, recipe identity) of each run. Two recipes of one
    label get tags made from their recipes when the leaderboard keys them: the label alone
    then names no row, and a side that names it with a tag is let be."""
    recipes: dict[str, set[str]] = {}
    for label, recipe in labels:
        recipes.setdefault(label, set()).add(recipe)
    repeated = {label for label, ids in recipes.items() if len(ids) > 1}
    known = {label for label in recipes if label not in repeated} | set(spec.references)
    for i, (_, a, b) in enumerate(spec.comparisons):
        for key, side in (("a", a), ("b", b)):
            if side in known or any(side.startswith(f"{r} [") for r in repeated):
                continue
            raise ConfigError(
                f"{spec.path}: compare[{i}].{key} = {side!r}: no policy of the suite is "
                f"labelled so (its labels: {', '.join(sorted(known))})"
            )


def _offline_units(
    spec: SuiteSpec, work: Path, runs: list[Unit], rows: dict[Path, str]
) -> list[Unit]:
    """The test frames of the suite's ``offline`` protocol (one collection per frame window
    its supervised runs read), each supervised run's ``eval-offline`` on them and the random
    baseline's for each of their seeds; none without the protocol. ``rows``: each run
    folder's leaderboard row label, which names its offline row where a backbone has several."""
    if spec.offline is None:
        return []
    o = spec.offline
    out: list[Unit] = []
    data: dict[int, Unit] = {}
    supervised = [u for u in runs if u.algo == "supervised"]
    for run in supervised:
        window = run.frames
        if window not in data:
            data[window] = _data_unit(work, o.family, "test", o.frames, o.seed, window)
            out.append(data[window])
        test = data[window].folder
        folder = work / "offline" / f"{run.folder.name}-on-{digest(test.name)}"
        argv: tuple[str, ...] = (
            "eval-offline", str(run.folder), "--data", str(test), "--out", str(folder)
        )
        out.append(Unit(
            "offline", f"offline {run.label}", folder, argv, (run.folder, test), run.algo,
            run.backbone, run.seed, run.recipe, run.frames, row=rows.get(run.folder, ""),
        ))
    if supervised:
        test = data[min(data)].folder
        for seed in sorted({u.seed for u in supervised}):
            folder = work / "offline" / f"random-seed{seed}-on-{digest(test.name)}"
            argv = ("eval-offline", "random", "--seed", str(seed), "--data", str(test),
                    "--out", str(folder))
            out.append(Unit("offline", f"offline random seed {seed}", folder, argv, (test,),
                            "random", "random", seed))
    return out



def _inputs(
    work: Path, grid: RunGrid, recipe: dict[str, Any], backbone: str
) -> list[tuple[str, Unit]]:
    """The (setting, unit) pairs a run of ``grid`` with ``backbone`` reads that the suite
    builds: supervised datasets (unless the suite names its own; with the privileged map
    for a backbone that reads it) and BC demos."""
    from rlnav.perception.registry import get_backbone

    out = []
    if grid.algo == "supervised":
        window = int(recipe.get("frames", 1))
        reads_map = "map" in get_backbone(backbone).obs_keys
        for key, split, frames, seed in (
            ("train_data", "train", recipe["train_frames"], recipe["data_seed"]),
            ("val_data", "val", recipe["val_frames"], recipe["data_seed"] + 1),
        ):
            if key not in grid.settings:
                out.append((key, _data_unit(
                    work, recipe["family"], split, frames, seed, window, reads_map)))
    if grid.demos is not None:
        out.append(("dataset", _demos_unit(work, grid.demos)))
    return out


def _ordered(runs: list[Unit]) -> list[Unit]:
    """Runs with every run after the runs it starts from."""
    done: set[Path] = set()
    out: list[Unit] = []
    pending = list(runs)
    while pending:
        ready = [u for u in pending if all(n in done or not n.match("runs/*") for n in u.needs)]
        if not ready:
            raise ConfigError("the suite's init_from entries form a cycle")
        for u in ready:
            out.append(u)
            done.add(u.folder)
            pending.remove(u)
    return out
