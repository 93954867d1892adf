# Clutter worlds: an open walled strip strewn with pillars and boxes around a wandering route.
family: clutter
splits:
  train: [0, 1000000]
  val: [1000000, 1100000]
  test: [1100000, 1200000]
params:
  length_m: [14.0, 26.0]
  width_m: [4.0, 8.0]
  density_per_m2: [0.08, 0.25]
  pillar_fraction: 0.5
  pillar_radius_m: [0.1, 0.35]
  box_size_m: [0.3, 1.0]
  route_clearance_m: 0.5
  waypoint_spacing_m: [2.5, 4.0]
  wall_thickness_m: 0.15
  ceiling_height_m: [2.6, 3.5]
