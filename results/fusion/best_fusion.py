"""Print the fusion (of stack, late, gru) whose seed-0 run scored best on validation.

    python results/fusion/best_fusion.py ALGO BACKBONE    # e.g. bc two-stage -> late

Validation is what each trainer kept its best checkpoint by: top-1 accuracy on the validation
frames (supervised), success then route progress on the validation worlds (BC, PPO). Test
episodes are never read. Ties go to the first of stack, late, gru.
"""

import json
import sys
from pathlib import Path

FUSED = ("stack", "late", "gru")


def validation_score(run: Path) -> tuple[float, ...]:
    """The run's best validation score (higher is better) from its config.json."""
    best = json.loads((run / "config.json").read_text())["best"]
    if "success" in best:  # BC and PPO: the best row of the learning curve
        return (float(best["success"]), float(best["route_progress"]))
    return (max(float(phase["val_score"]) for phase in best.values()),)  # supervised


def main(algo: str, backbone: str, root: Path = Path("runs/fusion")) -> str:
    scores = {f: validation_score(root / algo / f"{backbone}-{f}-seed0") for f in FUSED}
    return max(FUSED, key=lambda f: scores[f])  # max keeps the first of equal scores


if __name__ == "__main__":
    print(main(*sys.argv[1:3]))
