# Corridor worlds: straight and bent corridors 1.2-3 m wide, with side openings into alcoves.
# Each value is a number or a [low, high] range that every world draws from (metres, degrees).
family: corridor
splits:            # world seeds [first, last): train, validation and test never overlap
  train: [0, 1000000]
  val: [1000000, 1100000]
  test: [1100000, 1200000]
params:
  width_m: [1.2, 3.0]
  segment_length_m: [4.0, 9.0]
  bends: [0, 3]
  bend_angle_deg: [25.0, 90.0]
  side_openings: [0, 3]
  opening_width_m: [0.9, 1.8]
  alcove_depth_m: [0.8, 2.5]
  wall_thickness_m: 0.15
  ceiling_height_m: [2.4, 3.2]
