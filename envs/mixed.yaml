# Mixed worlds: each seed draws one of the other families (with that family's own parameters
# from its YAML file beside this one), in proportion to these weights.
family: mixed
splits:
  train: [0, 1000000]
  val: [1000000, 1100000]
  test: [1100000, 1200000]
params:
  corridor_weight: 1.0
  office_weight: 1.0
  clutter_weight: 1.0
