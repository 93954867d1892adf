"""``python -m rlnav.zoo SCRIPT [ARGS]``: an rl-baselines3-zoo script with rlnav's envs.

rl-zoo3's ``train`` and ``enjoy`` import the env's package with ``--gym-packages rlnav``; its
other scripts (``record_video``, ``record_training``, ...) take no such flag and fail with
``KeyError: 'rlnav/Corridor-v0'``. This runs any of them, unchanged, after importing rlnav (which
registers ``rlnav/Corridor-v0`` and the others)::

    python -m rlnav.zoo record_video --algo ppo --env rlnav/Corridor-v0 -f logs -n 200

For ``train --optimize`` it also keeps the hyperparameter file's features extractor: rl-zoo3's
samplers return a whole ``policy_kwargs`` that replaces the file's, so every trial tuned SB3's
default CNN instead of rlnav's backbone. Here the sampled ``net_arch`` and ``activation_fn`` go
into the file's ``policy_kwargs`` beside its ``features_extractor_class`` and
``features_extractor_kwargs``. It needs rl-zoo3 installed (its own virtual environment:
``policies/rl-zoo3/requirements.txt``).
"""

from __future__ import annotations

import runpy
import sys
from collections.abc import Callable
from typing import Any

import rlnav  # noqa: F401  (registers rlnav's Gymnasium envs)

KEPT = ("features_extractor_class", "features_extractor_kwargs")


def keep_backbone_when_optimizing() -> None:
    """Make ``ExperimentManager.objective`` merge each trial's sampled ``policy_kwargs`` into the
    file's features extractor instead of replacing it (see the module doc)."""
    from rl_zoo3 import exp_manager

    samplers: dict[str, Callable[..., dict[str, Any]]] = exp_manager.HYPERPARAMS_SAMPLER
    objective = exp_manager.ExperimentManager.objective
    if getattr(objective, "keeps_backbone", False):
        return

    def keeping(self: Any, trial: Any) -> float:
        given = self._hyperparams.get("policy_kwargs") or {}
        if isinstance(given, str):  # rl-zoo3 keeps the file's text until it builds the model
            given = eval(given)  # as rl-zoo3 itself reads the file
        kept = {k: v for k, v in given.items() if k in KEPT}
        sample = samplers[self.algo]

        def merged(*args: Any, **kwargs: Any) -> dict[str, Any]:
            out = sample(*args, **kwargs)
            if kept:
                out["policy_kwargs"] = {**(out.get("policy_kwargs") or {}), **kept}
            return out

        samplers[self.algo] = merged
        try:
            return objective(self, trial)
        finally:
            samplers[self.algo] = sample

    keeping.keeps_backbone = True  # type: ignore[attr-defined]
    exp_manager.ExperimentManager.objective = keeping


def main(argv: list[str] | None = None) -> int:
    """Run ``rl_zoo3.SCRIPT`` as ``python -m rl_zoo3.SCRIPT`` would, with rlnav imported."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-"):
        print("usage: python -m rlnav.zoo SCRIPT [ARGS]  (SCRIPT: train, enjoy, record_video, "
              "record_training, ...: rl_zoo3's modules)", file=sys.stderr)
        return 2
    script, rest = argv[0], argv[1:]
    try:
        import rl_zoo3  # noqa: F401
    except ImportError:
        print("rlnav.zoo: rl_zoo3 is not installed here; see policies/rl-zoo3/requirements.txt",
              file=sys.stderr)
        return 2
    if script == "train":
        keep_backbone_when_optimizing()
    sys.argv = [f"rl_zoo3.{script}", *rest]
    runpy.run_module(f"rl_zoo3.{script}", run_name="__main__", alter_sys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
