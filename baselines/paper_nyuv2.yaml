# The paper's reference numbers on NYUv2 (Yang et al., Table "Comparison of path prediction
# accuracy on NYUv2 dataset", %). rlnav's paper table prints them beside its own.
two-stage:       {accuracy: 64.07, top2_accuracy: 82.11, safe: 92.08, safe2m: 95.55}
two-stage-depth: {accuracy: 60.34, top2_accuracy: 78.09, safe: 90.68}
direct-rgb:      {accuracy: 39.20, top2_accuracy: 60.19, safe: 78.73}
random:          {accuracy: 20.23, top2_accuracy: 40.00, safe: 62.38}
