# Sourced by the run.sh of the study trained before rlnav.core.portable_math joined the reproducible
# mode (2026-12-22) that is not yet replaced by its suite: results/fusion. It keeps MKL's own
# vector math, so that they give their committed numbers on the machine kind that made them (AMD
# Zen, AVX2); without it the weights are the same on Intel and AMD CPUs but are not the committed
# ones (docs/reproducibility.md, "Results trained before portable math").
export RLNAV_PORTABLE_MATH=0
# The supervised runs they start from (runs/quickstart) must have been trained with that math too;
# `rlnav compare` with this setting writes its table to runs/, not over results/quickstart.
for cfg in runs/quickstart/*/config.json; do
  [ -f "$cfg" ] || continue
  if grep -q '"portable_math": true' "$cfg"; then
    echo "$cfg: trained with rlnav.core.portable_math; this study needs runs/quickstart trained with" \
      "RLNAV_PORTABLE_MATH=0: move runs/quickstart aside and run it again" >&2
    exit 2
  fi
done
