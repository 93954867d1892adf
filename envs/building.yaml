# A floor of an office building, for roam flights as the paper's untextured Gazebo building:
# 3-5 x 3-4 rooms (14-40 m a side) with corridors between every row and column of them, which
# meet, form loops and end at the outer wall; doors from 0.78 m; rooms with one door are dead
# ends. `textures="textureless"` gives plain colours, as the paper's test world.
family: building
splits:
  train: [0, 1000000]
  val: [1000000, 1100000]
  test: [1100000, 1200000]
params:
  room_columns: [3, 5]
  room_rows: [3, 4]
  room_size_m: [3.5, 6.0]
  corridor_width_m: [1.6, 2.6]
  door_width_m: [0.78, 1.2]
  doors_per_room: [1, 2]
  furniture_per_room: [1, 4]
  furniture_size_m: [0.4, 1.4]
  route_clearance_m: 0.45
  wall_thickness_m: 0.12
  ceiling_height_m: [2.4, 3.0]
