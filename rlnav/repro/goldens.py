"""Golden digests of every layer, so that a difference on another machine names its layer.

Each layer is computed from seeds alone and hashed (SHA-256 over the arrays' bytes):

| layer | what |
|---|---|
| ``worlds`` | geometry and look of 4 worlds a family (one with moving obstacles, one mirrored) |
| ``frames.rgb`` / ``frames.depth`` / ``frames.normal`` | 12 rendered frames of each family |
| ``labels`` | their cost labels (five costs and the argmin) |
| ``truth`` | their ``safe`` / ``safe@2m`` flags from the world's geometry |
| ``flights`` | 40 env steps a family (goal observation, reward, clearance, arc length, pose) |
| ``agents`` | the expert's and the route follower's choices along a flight |
| ``dataset`` | the content hash of a 48-frame dataset written by ``rlnav data collect`` |
| ``training`` | the weights after 4 Adam steps of the direct-RGB and two-stage classifiers |
| ``logits`` | the trained two-stage classifier's logits on fixed frames |
| ``policy-gradient`` | the two-stage net after 4 steps of PPO's clipped loss with entropy |

The torch layers need the reproducible mode (``rlnav.core.process_env``), set
before torch is imported. The committed values are in ``goldens.json`` beside this module, with
where they were made. ``rlnav doctor`` checks them; ``python -m rlnav.repro.goldens --json`` prints
this machine's. docs/reproducibility.md says what is promised.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

GOLDENS_FILE = Path(__file__).with_name("goldens.json")
FAMILIES = ("corridor", "office", "clutter", "mixed")
WORLD_LAYERS = ("worlds", "frames.rgb", "frames.depth", "frames.normal", "labels", "truth")
TORCH_LAYERS = ("training", "logits", "policy-gradient")
LAYERS = (*WORLD_LAYERS, "flights", "agents", "dataset", *TORCH_LAYERS)


class _Hash:
    def __init__(self) -> None:
        self._h = hashlib.sha256()

    def add(self, a: object, dtype: Any = None) -> None:
        arr = np.ascontiguousarray(np.asarray(a, dtype=dtype))
        self._h.update(f"{arr.dtype.str}{arr.shape}".encode())
        self._h.update(memoryview(arr).cast("B"))

    def text(self, s: str) -> None:
        self._h.update(s.encode())

    def hexdigest(self) -> str:
        return self._h.hexdigest()


def _worlds() -> str:
    from rlnav.world import generate_world, load_family

    h = _Hash()
    for family in FAMILIES:
        config = load_family(family)
        for seed in range(4):
            world = generate_world(config, seed, moving_obstacles=2 if seed == 1 else 0)
            if seed == 2:
                world = world.mirrored()
            for poly in world.obstacles:
                h.add(poly, np.float64)
            h.add(world.materials)
            h.add(world.route.points, np.float64)
            h.add(world.edge_texture_u)
            look = world.appearance
            for a in (look.colours, look.textures, look.light, look.texel_size, look.contrast):
                h.add(a)
            for m in world.moving:
                for part in (m.shape, m.start, m.end, [m.speed, m.phase]):
                    h.add(part)
                h.add([m.position(t) for t in (0.0, 1.3, 7.9)])
    return h.hexdigest()


def _frames() -> dict[str, str]:
    from rlnav.data.collect import CollectConfig, Collector

    hashes = {k: _Hash() for k in WORLD_LAYERS[1:]}
    for family in ("corridor", "office", "clutter"):
        shard = Collector(CollectConfig(family, "train", 12, 7, window=2)).shard(0, 12)
        hashes["frames.rgb"].add(shard["rgb"])
        hashes["frames.depth"].add(shard["depth"])
        hashes["frames.normal"].add(shard["normal"])
        hashes["labels"].add(shard["costs"])
        hashes["labels"].add(shard["label"])
        hashes["truth"].add(shard["safe"])
        hashes["truth"].add(shard["safe2m"])
    return {k: v.hexdigest() for k, v in hashes.items()}


def _flights() -> str:
    from rlnav.sim.env import NavEnv

    h = _Hash()
    for i, family in enumerate(FAMILIES):
        env = NavEnv(
            family,
            size=(16, 20),
            obs_keys=("rgb", "depth"),
            goal=True,
            moving_obstacles=2 if i == 1 else 0,
        )
        rng = np.random.default_rng(11)
        obs, info = env.reset(seed=21 + i)
        for _ in range(40):
            obs, reward, term, trunc, info = env.step(int(rng.integers(5)))
            for a in (obs["goal"], obs["rgb"], obs["depth"], info["pose"]):
                h.add(a)
            h.add([reward, info["clearance"], info["s"]], np.float64)
            if term or trunc:
                obs, info = env.reset()
        env.close()
    return h.hexdigest()


def _agents() -> str:
    from rlnav.agents.base import PRIVILEGED_KEY
    from rlnav.agents.expert import Expert
    from rlnav.agents.reference import RouteFollower
    from rlnav.sim.env import NavEnv

    h = _Hash()
    expert, follower = Expert(), RouteFollower()
    for family in ("office", "clutter"):
        env = NavEnv(family, size=(16, 20))
        obs, info = env.reset(seed=4)
        for _ in range(25):
            view = {**info, PRIVILEGED_KEY: env.privileged_view()}
            plan = expert.plan(view[PRIVILEGED_KEY])
            h.add(plan)
            h.add(follower.act(obs, view))
            obs, _, term, trunc, info = env.step(plan[0])
            h.add(info["pose"])
            if term or trunc:
                break
        env.close()
    return h.hexdigest()


def _dataset() -> str:
    from rich.console import Console

    from rlnav.data.collect import CollectConfig, collect
    from rlnav.data.format import FrameDataset

    with tempfile.TemporaryDirectory() as tmp:
        config = CollectConfig("mixed", "val", 48, 3, window=2, frames_per_shard=16)
        collect(config, Path(tmp) / "ds", console=Console(quiet=True))
        return FrameDataset.open(Path(tmp) / "ds").content_hash()


def _torch_layers() -> dict[str, str]:
    from rlnav.core.torch_setup import process_is_reproducible

    if not process_is_reproducible():
        raise RuntimeError(
            "the training goldens need the reproducible mode, set before torch is imported "
            "(rlnav.core.process_env.apply_reproducible_env; the rlnav command does it)"
        )
    out: dict[str, str] = {}
    out["training"], out["logits"] = _train_probe()
    out["policy-gradient"] = _policy_gradient_probe()
    return out


def _train_probe() -> tuple[str, str]:
    """(weights digest, logits digest) of 4 Adam steps of both classifiers, reproducible mode."""
    import torch

    from rlnav.algos.supervised.model import build_model
    from rlnav.core.torch_setup import torch_settings

    trained = {}
    with torch_settings(2, reproducible=True):
        h = _Hash()
        for backbone in ("direct-rgb", "two-stage"):
            torch.manual_seed(0)
            rng = np.random.default_rng(0)
            model = build_model(backbone, 64, 64, 80)
            keys = list(getattr(getattr(model, "backbone", model), "obs_keys", ["rgb"]))
            opt = torch.optim.Adam(model.parameters(), lr=1e-3)
            for _ in range(4):
                batch = _synthetic_batch(rng, 8)
                label = torch.from_numpy(rng.integers(0, 5, 8))
                loss = torch.nn.functional.cross_entropy(model({k: batch[k] for k in keys}), label)
                opt.zero_grad()
                loss.backward()
                opt.step()
            for name, t in sorted(model.state_dict().items()):
                h.text(name)
                h.add(t.detach().numpy())
            trained[backbone] = (model, keys)
        model, keys = trained["two-stage"]
        model.eval()
        batch = _synthetic_batch(np.random.default_rng(1), 4)
        with torch.no_grad():
            logits = _digest_of([model({k: batch[k] for k in keys}).numpy()])
    return h.hexdigest(), logits


def _policy_gradient_probe() -> str:
    """Weights digest of the two-stage net after 4 Adam steps of PPO's clipped surrogate with an
    entropy bonus, through ``torch.distributions.Categorical`` as stable-baselines3 computes it
    (its ``logsumexp`` runs MKL's vector math from inside ATen)."""
    import torch

    from rlnav.algos.supervised.model import build_model
    from rlnav.core.torch_setup import torch_settings

    with torch_settings(2, reproducible=True):
        torch.manual_seed(0)
        rng = np.random.default_rng(2)
        model = build_model("two-stage", 64, 64, 80)
        keys = list(getattr(getattr(model, "backbone", model), "obs_keys", ["rgb"]))
        opt = torch.optim.Adam(model.parameters(), lr=3e-4)
        for _ in range(4):
            batch = _synthetic_batch(rng, 8)
            actions = torch.from_numpy(rng.integers(0, 5, 8))
            advantages = torch.from_numpy(rng.normal(size=8).astype(np.float32))
            old_log_prob = torch.from_numpy(rng.uniform(-2.5, -0.5, 8).astype(np.float32))
            dist = torch.distributions.Categorical(logits=model({k: batch[k] for k in keys}))
            ratio = torch.exp(dist.log_prob(actions) - old_log_prob)
            surrogate = torch.min(advantages * ratio, advantages * ratio.clamp(0.8, 1.2))
            loss = -surrogate.mean() - 0.01 * dist.entropy().mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 0.5)
            opt.step()
        h = _Hash()
        for name, t in sorted(model.state_dict().items()):
            h.text(name)
            h.add(t.detach().numpy())
    return h.hexdigest()


def _synthetic_batch(rng: np.random.Generator, n: int) -> dict[str, Any]:
    import torch

    return {
        "rgb": torch.from_numpy(rng.integers(0, 256, (n, 64, 80, 3), dtype=np.uint8)),
        "depth": torch.from_numpy(rng.uniform(0.3, 8, (n, 64, 80)).astype(np.float32)),
        "normal": torch.from_numpy(rng.uniform(-1, 1, (n, 64, 80, 3)).astype(np.float32)),
    }


def _digest_of(arrays: Iterable[np.ndarray]) -> str:
    h = _Hash()
    for a in arrays:
        h.add(a)
    return h.hexdigest()


def compute(
    layers: Iterable[str] = LAYERS, progress: Callable[[str], None] | None = None
) -> dict[str, str]:
    """This machine's digest of each of ``layers`` (names from :data:`LAYERS`)."""
    wanted = list(layers)
    unknown = sorted(set(wanted) - set(LAYERS))
    if unknown:
        raise ValueError(f"unknown golden layers {unknown}; known: {', '.join(LAYERS)}")
    out: dict[str, str] = {}
    steps: list[tuple[tuple[str, ...], Callable[[], dict[str, str]]]] = [
        (("worlds",), lambda: {"worlds": _worlds()}),
        (("frames.rgb", "frames.depth", "frames.normal", "labels", "truth"), _frames),
        (("flights",), lambda: {"flights": _flights()}),
        (("agents",), lambda: {"agents": _agents()}),
        (("dataset",), lambda: {"dataset": _dataset()}),
        (TORCH_LAYERS, _torch_layers),
    ]
    for names, step in steps:
        if any(n in wanted for n in names):
            if progress is not None:
                progress(", ".join(n for n in names if n in wanted))
            out.update({k: v for k, v in step().items() if k in wanted})
    return {k: out[k] for k in LAYERS if k in out}


def read_goldens(path: Path = GOLDENS_FILE) -> tuple[dict[str, str], str]:
    """(layer -> SHA-256 hex, where they were made) from ``path``: the committed
    ``goldens.json``, or a record another machine's ``rlnav doctor --json`` wrote.

    Raises:
        ValueError: the file is not such a record (the message names the file and the key).
    """
    from rlnav.core.files import read_json

    record = read_json(Path(path), ValueError)
    digests = record.get("digests") if isinstance(record, dict) else None
    if not isinstance(digests, dict) or not all(
        k in LAYERS and isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v)
        for k, v in digests.items()
    ):
        raise ValueError(
            f"{path}: key 'digests' must map layer names ({', '.join(LAYERS)}) to SHA-256 "
            "hex digests"
        )
    cpu = record.get("cpu")
    made = record.get("made") or (cpu.get("model") if isinstance(cpu, dict) else None)
    return dict(digests), str(made or path)[:200]


def committed() -> dict[str, str]:
    """The committed golden digests (``goldens.json``), layer -> SHA-256 hex."""
    return read_goldens()[0]


def differing(found: dict[str, str], golden: dict[str, str] | None = None) -> list[str]:
    """The layers of ``found`` whose digest is not the committed one (or ``golden``'s)."""
    golden = committed() if golden is None else golden
    return [k for k, v in found.items() if golden.get(k) != v]


def main(argv: list[str] | None = None) -> int:
    """``python -m rlnav.repro.goldens [--layers a,b] [--json] [--write]``: this machine's digests;
    ``--write`` replaces the committed ones (run it only on the reference machine)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m rlnav.repro.goldens", description=__doc__)
    parser.add_argument("--layers", default=",".join(LAYERS))
    parser.add_argument("--json", action="store_true", help="print the digests as JSON")
    parser.add_argument("--write", metavar="WHERE", help="write goldens.json, saying where made")
    args = parser.parse_args(argv)
    if any(layer in TORCH_LAYERS for layer in args.layers.split(",")):
        from rlnav.core.process_env import apply_reproducible_env

        if "torch" not in sys.modules:
            apply_reproducible_env()
    found = compute(args.layers.split(","))
    if args.write:
        record = {"made": args.write, "digests": found}
        GOLDENS_FILE.write_text(json.dumps(record, indent=1) + "\n")
    if args.json:
        print(json.dumps(found, indent=1))
        return 0
    bad = differing(found)
    for layer, digest in found.items():
        print(f"{layer:17s} {digest}  {'DIFFERS' if layer in bad else 'ok'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
