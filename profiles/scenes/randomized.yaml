# Domain-randomised training family (issue 14): far wider colours, textures, lights, camera
# mounts, distractors and depth ranges than warehouse.yaml, so that a net trained on it cannot
# lean on the generator's palette and has to use shape and height over the floor. Keys left out
# keep warehouse.yaml's values. Never used for testing: the shift_*.yaml families are.
name: randomized
description: Domain-randomised warehouses (colours, textures, lights, camera 0.3-2.5 m, 8 m depth).
camera:
  height_m: [0.3, 2.5]
  pitch_deg: [0.0, 32.0]
  yaw_deg: [-30.0, 30.0]
  roll_deg: [-3.0, 3.0]
  lateral_fraction: [-0.7, 0.7]
hall:
  aisle_width_m: [2.8, 7.0]
  open_hall_probability: 0.4
  open_hall_width_m: [7.0, 22.0]
  end_wall_distance_m: [10.0, 40.0]
  ceiling_height_m: [4.0, 12.0]
  rack_probability: 0.85
  rack_depth_m: [0.7, 1.4]
  rack_bay_width_m: [1.8, 3.3]
  rack_levels: [1, 6]
  rack_level_height_m: [1.0, 2.0]
  rack_fill_probability: 0.65
  upright_colours: [[0.1, 0.25, 0.6], [0.55, 0.55, 0.58], [0.2, 0.2, 0.22], [0.9, 0.75, 0.1],
                    [0.15, 0.45, 0.2], [0.8, 0.8, 0.8], [0.7, 0.1, 0.1]]
  beam_colours: [[0.95, 0.45, 0.05], [0.9, 0.6, 0.1], [0.75, 0.15, 0.1], [0.2, 0.4, 0.8],
                 [0.5, 0.5, 0.5], [0.9, 0.9, 0.85], [0.1, 0.1, 0.1]]
  wall_colours: [[0.85, 0.85, 0.82], [0.7, 0.72, 0.75], [0.6, 0.65, 0.6], [0.8, 0.78, 0.7],
                 [0.45, 0.4, 0.35], [0.3, 0.35, 0.45], [0.65, 0.3, 0.25]]
  ceiling_colours: [[0.75, 0.75, 0.78], [0.5, 0.52, 0.55], [0.3, 0.3, 0.32]]
  column_count: [0, 4]
  column_width_m: [0.25, 0.7]
  column_colours: [[0.7, 0.7, 0.7], [0.9, 0.8, 0.1], [0.3, 0.3, 0.35], [0.85, 0.4, 0.1],
                   [0.2, 0.4, 0.7]]
  door_count: [0, 3]
floor:
  # concrete, epoxy (green, grey-blue, red-brown, beige, blue), asphalt, light screed
  colours: [[0.55, 0.55, 0.53], [0.62, 0.6, 0.56], [0.45, 0.46, 0.47], [0.3, 0.5, 0.35],
            [0.4, 0.45, 0.55], [0.55, 0.3, 0.25], [0.7, 0.65, 0.5], [0.2, 0.3, 0.6],
            [0.16, 0.16, 0.17], [0.78, 0.78, 0.76]]
  texture_contrast: [0.03, 0.35]
  stain_strength: [0.0, 0.8]
  lane_probability: 0.8
  lane_colours: [[0.95, 0.8, 0.1], [0.92, 0.92, 0.9], [0.85, 0.15, 0.1], [0.15, 0.35, 0.85],
                 [0.15, 0.6, 0.25], [0.95, 0.5, 0.05], [0.08, 0.08, 0.08]]
  lane_width_m: [0.05, 0.2]
  gloss: [0.0, 0.8]
pallets:
  count: [1, 6]
  loaded_probability: 0.45
  load_height_m: [0.2, 1.6]
  distance_m: [1.0, 9.0]
  # wood (fresh, weathered, dark), grey and blue/red-painted wood, black/blue/grey plastic
  wood_colours: [[0.78, 0.62, 0.42], [0.7, 0.55, 0.36], [0.55, 0.5, 0.45], [0.82, 0.7, 0.5],
                 [0.42, 0.33, 0.24], [0.5, 0.5, 0.5], [0.15, 0.3, 0.65], [0.7, 0.15, 0.1],
                 [0.1, 0.1, 0.1], [0.1, 0.25, 0.55], [0.35, 0.36, 0.38]]
  # cardboard, white / clear / black film, coloured goods
  load_colours: [[0.7, 0.52, 0.32], [0.6, 0.45, 0.3], [0.85, 0.85, 0.88], [0.3, 0.45, 0.7],
                 [0.8, 0.2, 0.15], [0.92, 0.93, 0.95], [0.7, 0.75, 0.78], [0.1, 0.1, 0.1],
                 [0.2, 0.55, 0.3], [0.9, 0.75, 0.2]]
persons:
  count: [0, 4]
  distance_m: [1.0, 9.0]
  hivis_colours: [[0.95, 0.95, 0.1], [1.0, 0.55, 0.05], [0.4, 0.95, 0.2], [0.95, 0.3, 0.5]]
  clothing_colours: [[0.15, 0.18, 0.3], [0.1, 0.1, 0.1], [0.35, 0.35, 0.38], [0.5, 0.15, 0.1],
                     [0.2, 0.35, 0.2], [0.75, 0.75, 0.72], [0.5, 0.1, 0.5], [0.9, 0.6, 0.2],
                     [0.2, 0.4, 0.8], [0.6, 0.5, 0.35]]
forklifts:
  count: [0, 2]
  distance_m: [2.0, 12.0]
  liveries: [[0.95, 0.72, 0.05], [0.78, 0.1, 0.08], [0.95, 0.45, 0.05], [0.2, 0.45, 0.25],
             [0.25, 0.3, 0.55], [0.6, 0.6, 0.62], [0.1, 0.1, 0.12], [0.85, 0.85, 0.9],
             [0.5, 0.1, 0.6]]
markers:
  count: [1, 4]
  size_m: [0.2, 0.8]
  distance_m: [1.0, 6.0]
  filled_probability: 0.35
  paint_colours: [[0.95, 0.95, 0.93], [0.95, 0.85, 0.1], [0.85, 0.15, 0.1], [0.15, 0.35, 0.85],
                  [0.15, 0.6, 0.25], [0.95, 0.5, 0.05], [0.08, 0.08, 0.08]]
  line_fraction: [0.04, 0.2]
clutter:
  count: [2, 12]
  size_m: [0.15, 1.4]
  distance_m: [1.0, 14.0]
  colours: [[0.7, 0.52, 0.32], [0.2, 0.35, 0.65], [0.15, 0.5, 0.2], [0.6, 0.6, 0.6],
            [0.1, 0.1, 0.1], [0.85, 0.3, 0.1], [0.9, 0.9, 0.9], [0.8, 0.7, 0.1], [0.5, 0.2, 0.5]]
lighting:
  ambient: [0.1, 0.7]
  key: [0.2, 1.2]
  key_elevation_deg: [20.0, 89.0]
  exposure: [0.6, 1.8]
  white_balance: 0.12
  unevenness: [0.0, 0.5]
  specular: [0.0, 0.8]
  colour_temperature_k: [2700.0, 8000.0]
  extra_lights: [0, 2]
  extra_intensity: [0.1, 0.6]
depth_sensor:
  range_m: [0.5, 8.0]
  max_range_m: [4.5, 8.0]
  noise_scale: [0.5, 3.0]
colour_sensor:
  noise_sigma: [1.0, 8.0]
  shot_noise: [0.0, 1.0]
  blur_sigma_px: [0.0, 1.5]
  motion_blur_px: [0.0, 4.0]
  vignetting: [0.0, 0.5]
appearance:
  # one draw per object: hue rotation ±deg, saturation / value x (1 ± s), or (probability) a
  # uniformly random colour
  ground: {hue_deg: 30.0, saturation: 0.4, value: 0.35, random_probability: 0.25,
           random_saturation: [0.0, 0.6], random_value: [0.1, 0.9]}
  pallet: {hue_deg: 25.0, saturation: 0.4, value: 0.35, random_probability: 0.3}
  person: {hue_deg: 20.0, saturation: 0.3, value: 0.3, random_probability: 0.2}
  forklift: {hue_deg: 40.0, saturation: 0.4, value: 0.3, random_probability: 0.4}
  marker: {hue_deg: 30.0, saturation: 0.3, value: 0.2, random_probability: 0.3,
           random_value: [0.5, 1.0]}
  void: {hue_deg: 60.0, saturation: 0.5, value: 0.4, random_probability: 0.5}
