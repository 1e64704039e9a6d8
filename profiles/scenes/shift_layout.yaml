# Appearance-shift TEST family (issue 14; never used in training): another layout and camera —
# a high mount pitched well down (1.7-2.2 m, 14-26 deg), wide open halls with columns and
# doors, dense clutter, large far markers, depth to 7 m — with other rack and floor colours.
name: shift_layout
description: High camera (1.7-2.2 m, 14-26 deg), open halls with columns, dense clutter.
camera:
  height_m: [1.7, 2.2]
  pitch_deg: [14.0, 26.0]
hall:
  open_hall_probability: 0.7
  open_hall_width_m: [12.0, 25.0]
  rack_levels: [3, 6]
  upright_colours: [[0.9, 0.75, 0.1], [0.7, 0.1, 0.1]]
  beam_colours: [[0.5, 0.5, 0.5], [0.9, 0.9, 0.85]]
  column_count: [2, 5]
  column_colours: [[0.85, 0.4, 0.1], [0.9, 0.9, 0.9]]
  door_count: [1, 3]
floor:
  colours: [[0.3, 0.5, 0.35], [0.7, 0.65, 0.5]]
  stain_strength: [0.3, 0.8]
pallets:
  count: [3, 7]
  distance_m: [2.0, 10.0]
clutter:
  count: [8, 14]
markers:
  count: [2, 4]
  size_m: [0.5, 0.8]
  line_fraction: [0.12, 0.2]
depth_sensor:
  range_m: [0.5, 7.0]
