#!/usr/bin/env bash
# The privileged expert's success on each family's train and test worlds (the ceiling for BC and
# an upper line in every table), beside the privileged route follower. About 2 minutes:
#   python3 -m uv run --frozen bash results/expert/run.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
for split in train test; do
  for task in route roam; do
    rlnav eval expert route-follower --family corridor --family office --family clutter \
      --family mixed --task $task --split $split --episodes 50 --seed 0 \
      --out results/expert/$split-$task
  done
done
python results/expert/table.py > /dev/null  # results/expert/table.md, in docs/evaluation.md
