# The paper's flight test: the main suite's policies (and its references) flown in `building`
# test worlds, roam task: no goal, 1,000 steps (500 m) unless a collision ends the flight
# first. It trains nothing of its own: the main suite's runs are its runs.
#   rlnav suite results/flight/suite.yaml && rlnav flight results/flight
# building.png (the first test floor, untextured, as the paper's world):
#   rlnav env show building --split test --textureless --out results/flight/building.png
name: flight
threads: 1
include: [../main/suite.yaml]
evaluate:
  families: [building]
  task: roam
  split: test
  episodes: 20
  seed: 0
