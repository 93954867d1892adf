"""A suite file (``results/<suite>/suite.yaml``): the grid of runs and how they are evaluated.

::

    name: smoke                      # the suite's name (its plan and report say it)
    threads: 1                       # torch threads of every run (part of what it learns:
                                     # reproducible mode gives the same weights for the
                                     # same thread count, not across counts)
    include: [../other/suite.yaml]   # optional: other suites whose runs and references join
    references: [random, straight]   # reference policies flown beside the runs
    runs:                            # each entry: one algo x backbones x seeds, one recipe
      - algo: supervised
        backbones: [two-stage, direct-rgb]
        seeds: [0, 1, 2]
        set: {epochs: 6, train_frames: 1500, family: corridor}   # recipe settings (--set)
      - algo: bc
        backbones: [direct-rgb]
        seeds: [0]
        demos: {family: corridor, episodes: 50}                  # recorded once, shared
      - algo: ppo
        backbones: [two-stage]
        seeds: [0]
        set: {backbone_mode: frozen, total_timesteps: 20000}
        init_from: supervised        # each seed starts from the suite's supervised run of
                                     # the same backbone and seed ("supervised [goal]": the
                                     # one tagged goal)
        tag: corridor                # optional: shown after the label, "ppo two-stage/frozen
                                     # [corridor]", to tell this recipe from the algo's others
      - algo: bc
        backbones: [direct-rgb]
        seeds: [0]
        demos: {family: corridor, episodes: 50}
        set: {dagger_rounds: 4}
        fly: last                    # optional: which of the run's policies is flown: "best"
        tag: final                   # (default: what the run keeps, for BC its validation-best
                                     # checkpoint) or "last" (BC only: its last checkpoint).
                                     # Not part of the run's identity: one run flown both ways
                                     # is trained once (its entries need different tags)
    evaluate:                        # the protocol: the same episodes for every policy
      families: [corridor, office]
      task: route
      split: test
      episodes: 200                  # test episodes per family
      seed: 0                        # episode i starts from seed + i in world first + i
    compare:                         # questions answered on the same episodes (paired)
      - {name: two-stage vs direct-rgb, a: supervised two-stage, b: supervised direct-rgb}
    offline:                         # optional: the paper's offline table of the supervised
      family: mixed                  # runs (and random) on cost-labelled test frames the
      frames: 2000                   # suite collects (rlnav eval-offline, rlnav paper-table)
      seed: 2

Every key is typed and checked like a recipe: a misspelt key, a wrong type, an unknown algo,
backbone or family, or a ``set`` value the algo's recipe refuses is one
:class:`~rlnav.world.config.ConfigError` naming the file and the key (``runs[1].set.epochs``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rlnav.core.json_values import is_whole
from rlnav.core.settings import ConfigError, setting, settings_from, shown, unknown_key_error
from rlnav.sim.settings import OBS_KEYS, TASKS
from rlnav.world.config import SPLITS, read_yaml

MAX_INCLUDE_DEPTH = 8
TOP_KEYS = (
    "name", "include", "threads", "references", "runs", "evaluate", "compare", "offline"
)
COMPARE_KEYS = ("name", "a", "b")
RUN_KEYS = ("algo", "backbones", "seeds", "set", "demos", "init_from", "tag", "fly")
FLY_CHOICES = ("best", "last")
MAX_TAG_CHARS = 40
DEMO_KEYS = ("family", "episodes", "seed", "task", "images", "size")


@dataclass(frozen=True)
class RunGrid:
    """One entry of ``runs``: ``algo`` on each backbone and seed with one recipe."""

    algo: str
    backbones: tuple[str, ...]
    seeds: tuple[int, ...]
    settings: dict[str, Any] = field(default_factory=dict)  # the recipe's ``--set`` values
    demos: dict[str, Any] | None = None  # BC: the demos to record (DemoSpec keywords)
    init_from: str = ""  # an algo of this suite whose run of the same backbone and seed starts it
    where: str = ""  # "FILE: runs[i]" for messages
    tag: str = ""  # the label's tag (``algo backbone [tag]``); not part of the runs' identity
    fly: str = "best"  # which policy of each run is flown (FLY_CHOICES); not part of it either


@dataclass(frozen=True)
class Protocol:
    """How every policy is evaluated (a suite's ``evaluate`` mapping)."""

    families: tuple[str, ...] = setting(("corridor",), doc="world families", length=(1, 64))
    task: str = setting("route", choices=TASKS, doc="the env's task")
    split: str = setting("test", choices=SPLITS, doc="the families' split")
    episodes: int = setting(20, 1, 1_000_000, "episodes per family")
    seed: int = setting(0, 0, 2**31 - 1, "the first episode's seed")


@dataclass(frozen=True)
class OfflineProtocol:
    """The paper's offline evaluation (a suite's ``offline`` mapping): every supervised run and
    the random baseline on cost-labelled frames of a family's test split."""

    family: str = setting("mixed", doc="the family the test frames come from")
    frames: int = setting(2000, 1, 10**7, "test frames collected")
    seed: int = setting(2, 0, 2**31 - 1, "the collection's seed")


@dataclass(frozen=True)
class SuiteSpec:
    """A suite: its name, the runs' grids, the reference policies and the protocol."""

    name: str
    path: Path
    grids: tuple[RunGrid, ...]
    references: tuple[str, ...]
    protocol: Protocol
    threads: int = 1
    comparisons: tuple[tuple[str, str, str], ...] = ()  # (name, label a, label b)
    offline: OfflineProtocol | None = None
    includes: tuple[Path, ...] = ()  # every suite file it includes, however deep


def init_source(text: str) -> tuple[str, str]:
    """(algo, tag) of a run entry's ``init_from``: ``supervised`` or ``supervised [goal]``."""
    text = text.strip()
    if text.endswith("]") and " [" in text:
        algo, tag = text[:-1].split(" [", 1)
        return algo.strip(), tag.strip()
    return text, ""


def _expect(ok: bool, path: Path, key: str, value: Any, what: str) -> None:
    if not ok:
        raise ConfigError(f"{path}: key '{key}' = {shown(value)} is not valid; expected {what}")


def _names(path: Path, key: str, value: Any) -> tuple[str, ...]:
    _expect(
        isinstance(value, list) and all(isinstance(v, str) and v for v in value),
        path,
        key,
        value,
        "a list of names",
    )
    return tuple(value)


def _check_keys(path: Path, where: str, raw: Any, allowed: tuple[str, ...], what: str) -> None:
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: key '{where}' = {shown(raw)} is not valid; expected a mapping")
    for key in raw:
        if key not in allowed:
            name = f"{where}.{key}" if where else str(key)
            raise unknown_key_error(path, name, what, list(allowed))


def _grid(path: Path, i: int, raw: Any) -> RunGrid:
    from rlnav.algos.registry import AlgoError, get_algo, known_algos
    from rlnav.perception.registry import known_backbones

    where = f"runs[{i}]"
    _check_keys(path, where, raw, RUN_KEYS, "a key of a suite's run entry")
    for key in ("algo", "backbones", "seeds"):
        if key not in raw:
            raise ConfigError(f"{path}: key '{where}.{key}' missing")
    algo = raw["algo"]
    _expect(
        algo in known_algos(), path, f"{where}.algo", algo, "one of " + ", ".join(known_algos())
    )
    backbones = _names(path, f"{where}.backbones", raw["backbones"])
    for b in backbones:
        _expect(
            b in known_backbones(),
            path,
            f"{where}.backbones",
            b,
            "backbones among " + ", ".join(known_backbones()),
        )
    seeds = raw["seeds"]
    _expect(
        isinstance(seeds, list)
        and bool(seeds)
        and all(is_whole(s, 0, 2**31 - 1) for s in seeds)
        and len(set(seeds)) == len(seeds),
        path,
        f"{where}.seeds",
        seeds,
        "a list of distinct seeds >= 0",
    )
    settings = raw.get("set", {}) or {}
    _expect(isinstance(settings, dict), path, f"{where}.set", settings, "a mapping of settings")
    demos = raw.get("demos")
    if demos is not None:
        _check_keys(path, f"{where}.demos", demos, DEMO_KEYS, "a demo setting")
        if "family" not in demos or "episodes" not in demos:
            raise ConfigError(f"{path}: key '{where}.demos' needs family and episodes")
        if algo != "bc":
            raise ConfigError(f"{path}: key '{where}.demos': only bc runs train on demos")
        images = demos.get("images", ["rgb"])
        if not (
            isinstance(images, list) and "rgb" in images and set(images) <= set(OBS_KEYS)
        ):
            raise ConfigError(
                f"{path}: key '{where}.demos.images' = {images!r}; expected a list of rgb and "
                "optionally depth, normal, map (a demo records the RGB a camera policy reads)"
            )
        if "dataset" in settings:
            raise ConfigError(
                f"{path}: key '{where}.set.dataset': give demos or a dataset, not both"
            )
    init_from = raw.get("init_from", "")
    _expect(isinstance(init_from, str), path, f"{where}.init_from", init_from, "an algo's name")
    if init_from and "init_from" in settings:
        raise ConfigError(f"{path}: key '{where}.set.init_from': give init_from once")
    tag = raw.get("tag", "")
    _expect(
        isinstance(tag, str)
        and len(tag) <= MAX_TAG_CHARS
        and all(c.isalnum() or c in " -_.+=" for c in tag),
        path,
        f"{where}.tag",
        tag,
        f"a short name (up to {MAX_TAG_CHARS} letters, digits, spaces and - _ . + =)",
    )
    fly = raw.get("fly", "best")
    _expect(fly in FLY_CHOICES, path, f"{where}.fly", fly, "best or last")
    if fly == "last" and algo != "bc":
        raise ConfigError(
            f"{path}: key '{where}.fly' = 'last': only bc runs keep a last checkpoint that "
            "loads as a policy (checkpoints/last/pretrained_model)"
        )
    grid = RunGrid(
        algo, backbones, tuple(seeds), dict(settings), demos, init_from, f"{path}: {where}",
        tag.strip(), fly,
    )
    plugin = get_algo(algo)
    try:  # the recipe's own checks, each error named by the suite's key
        check_settings(plugin, path, where, grid.settings)
    except AlgoError as exc:
        raise ConfigError(f"{path}: key '{where}.algo': {exc}") from None
    return grid


def check_settings(plugin: Any, path: Path, where: str, settings: dict[str, Any]) -> Any:
    """The algo's recipe with ``settings`` over its packaged file, each refusal re-worded to
    name the suite file and ``runs[i].set.KEY``."""
    try:
        return plugin.load_config(overrides=settings)
    except ConfigError as exc:
        text = str(exc)
        if text.startswith("--set: "):
            text = text.removeprefix("--set: ").replace("key '", f"key '{where}.set.", 1)
            raise ConfigError(f"{path}: {text}") from None
        raise


def _protocol(path: Path, raw: Any) -> Protocol:
    from rlnav.world.config import known_families, resolve_family_path

    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: key 'evaluate' = {shown(raw)} is not valid; expected a mapping")
    protocol = settings_from(
        Protocol, raw, lambda key: (path, f"evaluate.{key}"),
        "a key of a suite's evaluation protocol",
    )
    for f in protocol.families:
        if f not in known_families():
            try:
                resolve_family_path(f)
            except ConfigError as exc:
                raise ConfigError(f"{path}: key 'evaluate.families': {exc}") from None
    return protocol


def load_suite(path: Path, _depth: int = 0) -> SuiteSpec:
    """The suite file at ``path``, checked (see module doc); included suites' runs and
    references join its own (the including file's protocol and name hold)."""
    from rlnav.agents import REFERENCE_NAMES

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such suite file")
    raw = read_yaml(path)
    _check_keys(path, "", raw, TOP_KEYS, "a key of a suite file")
    name = raw.get("name", path.parent.name)
    _expect(
        isinstance(name, str) and name.replace("-", "").replace("_", "").isalnum(),
        path,
        "name",
        name,
        "a name of letters, digits, - and _",
    )
    grids: list[RunGrid] = []
    references: list[str] = []
    includes: list[Path] = []
    include = raw.get("include", []) or []
    for other in _names(path, "include", include):
        if _depth >= MAX_INCLUDE_DEPTH:
            raise ConfigError(f"{path}: key 'include': included more than {MAX_INCLUDE_DEPTH} deep")
        inner = load_suite((path.parent / other), _depth + 1)
        grids += inner.grids
        references += inner.references
        includes += [inner.path.resolve(), *inner.includes]
    for ref in _names(path, "references", raw.get("references", []) or []):
        _expect(
            ref in REFERENCE_NAMES,
            path,
            "references",
            ref,
            "reference policies among " + ", ".join(REFERENCE_NAMES),
        )
        references.append(ref)
    runs = raw.get("runs", []) or []
    _expect(isinstance(runs, list), path, "runs", runs, "a list of run entries")
    grids += [_grid(path, i, entry) for i, entry in enumerate(runs)]
    if not grids and not references:
        raise ConfigError(f"{path}: no runs and no references; nothing to evaluate")
    protocol = _protocol(path, raw.get("evaluate", {}) or {})
    threads = raw.get("threads", 1)
    _expect(is_whole(threads, 1, 64), path, "threads", threads, "a whole number in [1, 64]")
    for g in grids:
        if not g.init_from:
            continue
        algo, tag = init_source(g.init_from)
        if not any(h.algo == algo and h.tag == tag for h in grids):
            tagged = sorted({f"{h.algo} [{h.tag}]" if h.tag else h.algo for h in grids})
            raise ConfigError(
                f"{g.where}.init_from = {g.init_from!r}: no such runs here (the suite's runs: "
                + ", ".join(tagged) + ")"
            )
        if all(h.fly != "best" for h in grids if h.algo == algo and h.tag == tag):
            raise ConfigError(
                f"{g.where}.init_from = {g.init_from!r}: those runs are flown last; a run starts "
                "from the policy its source keeps, so name an entry flown best"
            )
    comparisons = []
    entries = raw.get("compare", []) or []
    _expect(isinstance(entries, list), path, "compare", entries, "a list of {name, a, b}")
    for i, entry in enumerate(entries):
        _check_keys(path, f"compare[{i}]", entry, COMPARE_KEYS, "a key of a comparison")
        for key in COMPARE_KEYS:
            value = entry.get(key)
            _expect(
                isinstance(value, str) and bool(value),
                path,
                f"compare[{i}].{key}",
                value,
                "a name (a and b: policies' labels in the leaderboard)",
            )
        comparisons.append((entry["name"], entry["a"], entry["b"]))
    return SuiteSpec(
        name,
        path,
        tuple(grids),
        tuple(dict.fromkeys(references)),
        protocol,
        threads,
        tuple(comparisons),
        _offline(path, raw.get("offline")),
        tuple(dict.fromkeys(includes)),
    )


def _offline(path: Path, raw: Any) -> OfflineProtocol | None:
    """The ``offline`` mapping checked (its family a built-in one: the frames are the family's
    test split), or None where the suite has none."""
    from rlnav.world.config import known_families

    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: key 'offline' = {shown(raw)} is not valid; expected a mapping")
    offline = settings_from(
        OfflineProtocol, raw, lambda key: (path, f"offline.{key}"),
        "a key of a suite's offline evaluation",
    )
    _expect(
        offline.family in known_families(), path, "offline.family", offline.family,
        "a built-in family: " + ", ".join(known_families()),
    )
    return offline


def replace_protocol(spec: SuiteSpec, **changes: Any) -> SuiteSpec:
    """``spec`` with protocol fields changed (tests, ``--episodes``)."""
    return dataclasses.replace(spec, protocol=dataclasses.replace(spec.protocol, **changes))
