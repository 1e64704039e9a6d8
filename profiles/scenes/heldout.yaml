# A held-out variant for generalisation checks: other lighting, colours and camera mount.
# Only the differences from warehouse.yaml are listed; everything else keeps its default.
name: heldout
description: Dim, warm-lit hall with green epoxy floors, a lower trolley and unseen liveries.
camera:
  height_m: [0.7, 0.95]
  pitch_deg: [4.0, 14.0]
hall:
  aisle_width_m: [3.5, 6.0]
  open_hall_probability: 0.5
  upright_colours: [[0.85, 0.85, 0.2], [0.3, 0.3, 0.3]]
  beam_colours: [[0.2, 0.5, 0.9], [0.85, 0.85, 0.85]]
  wall_colours: [[0.55, 0.45, 0.4], [0.4, 0.42, 0.5]]
floor:
  colours: [[0.3, 0.5, 0.35], [0.35, 0.35, 0.45], [0.6, 0.52, 0.45]]
  lane_colours: [[0.9, 0.2, 0.15], [0.2, 0.5, 0.9]]
  gloss: [0.3, 0.8]
pallets:
  wood_colours: [[0.6, 0.45, 0.3], [0.45, 0.4, 0.38]]
  load_colours: [[0.2, 0.2, 0.2], [0.9, 0.9, 0.9], [0.1, 0.5, 0.4]]
persons:
  hivis_colours: [[0.1, 0.95, 0.3]]
  clothing_colours: [[0.5, 0.1, 0.5], [0.9, 0.6, 0.2], [0.05, 0.05, 0.05]]
forklifts:
  liveries: [[0.1, 0.1, 0.12], [0.85, 0.85, 0.9], [0.5, 0.1, 0.6]]
lighting:
  ambient: [0.1, 0.25]
  key: [0.3, 0.6]
  exposure: [1.2, 1.8]
  white_balance: 0.15
  unevenness: [0.2, 0.5]
colour_sensor:
  noise_sigma: [3.0, 7.0]
