# Office worlds: rooms joined by doors from 0.78 m wide, with furniture boxes kept off the route.
family: office
splits:
  train: [0, 1000000]
  val: [1000000, 1100000]
  test: [1100000, 1200000]
params:
  rooms: [2, 4]
  room_size_m: [3.0, 6.0]
  door_width_m: [0.78, 1.2]
  furniture_per_room: [1, 4]
  furniture_size_m: [0.4, 1.4]
  route_clearance_m: 0.45
  wall_thickness_m: 0.12
  ceiling_height_m: [2.4, 3.0]
