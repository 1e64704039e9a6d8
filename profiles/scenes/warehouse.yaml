# The default synthetic warehouse (edgeseg synth --scene warehouse). Every random choice of the
# generator is drawn from the ranges below; [min, max] with min == max fixes a value. Colours are
# RGB in [0, 1], lengths metres, angles degrees. World: X right, Y along the aisle, Z up.
# Keys left out keep these defaults, so a variant lists only what it changes (see heldout.yaml).
name: warehouse
description: Pallet-rack aisles and open halls with pallets, people, forklifts and floor markers.
camera:
  # Kinect v2 colour camera at 1920x1080 (scaled to --resolution), on a trolley (thesis § 4.1).
  fx: 1081.37
  fy: 1081.37
  cx: 959.5
  cy: 539.5
  width: 1920
  height: 1080
  height_m: [1.0, 1.5]
  pitch_deg: [8.0, 22.0]          # down from horizontal
  yaw_deg: [-20.0, 20.0]          # relative to the aisle
  roll_deg: [-1.5, 1.5]
  lateral_fraction: [-0.5, 0.5]   # offset from the aisle centre, fraction of the half-width
  jitter_height_m: 0.01           # per-frame wobble (1 sigma)
  jitter_pitch_deg: 0.5
  jitter_roll_deg: 0.5
hall:
  aisle_width_m: [3.0, 4.5]
  open_hall_probability: 0.3
  open_hall_width_m: [8.0, 18.0]
  end_wall_distance_m: [14.0, 40.0]
  ceiling_height_m: [6.0, 10.0]
  rack_probability: 0.9
  rack_depth_m: [0.9, 1.2]
  rack_bay_width_m: [2.5, 2.9]
  rack_levels: [2, 5]
  rack_level_height_m: [1.3, 1.8]
  rack_fill_probability: 0.75
  upright_colours: [[0.1, 0.25, 0.6], [0.55, 0.55, 0.58], [0.2, 0.2, 0.22]]
  beam_colours: [[0.95, 0.45, 0.05], [0.9, 0.6, 0.1], [0.75, 0.15, 0.1]]
  wall_colours: [[0.85, 0.85, 0.82], [0.7, 0.72, 0.75], [0.6, 0.65, 0.6], [0.8, 0.78, 0.7]]
  ceiling_colours: [[0.75, 0.75, 0.78], [0.5, 0.52, 0.55]]
floor:
  colours: [[0.55, 0.55, 0.53], [0.62, 0.6, 0.56], [0.45, 0.46, 0.47], [0.5, 0.52, 0.5]]
  texture_contrast: [0.06, 0.18]
  stain_strength: [0.0, 0.35]
  lane_probability: 0.8
  lane_colours: [[0.95, 0.8, 0.1], [0.92, 0.92, 0.9]]
  lane_width_m: [0.08, 0.15]
  gloss: [0.0, 0.4]
pallets:
  # EUR pallets, 1.2 x 0.8 x 0.144 m; stacks on the floor in view, some loaded (the load is void).
  count: [1, 5]
  stack_size: [1, 4]
  loaded_probability: 0.4
  load_height_m: [0.3, 1.3]
  distance_m: [1.6, 9.0]
  wood_colours: [[0.78, 0.62, 0.42], [0.7, 0.55, 0.36], [0.55, 0.5, 0.45], [0.82, 0.7, 0.5]]
  load_colours: [[0.7, 0.52, 0.32], [0.6, 0.45, 0.3], [0.85, 0.85, 0.88], [0.3, 0.45, 0.7],
                 [0.8, 0.2, 0.15]]
persons:
  count: [0, 4]
  height_m: [1.55, 1.95]
  distance_m: [1.8, 9.0]
  stride: [0.0, 1.0]              # walking-cycle amplitude; 0 = standing
  hivis_probability: 0.5
  hivis_colours: [[0.95, 0.95, 0.1], [1.0, 0.55, 0.05]]
  clothing_colours: [[0.15, 0.18, 0.3], [0.1, 0.1, 0.1], [0.35, 0.35, 0.38], [0.5, 0.15, 0.1],
                     [0.2, 0.35, 0.2], [0.75, 0.75, 0.72]]
  skin_colours: [[0.95, 0.78, 0.65], [0.8, 0.6, 0.45], [0.55, 0.38, 0.26], [0.35, 0.24, 0.17]]
  helmet_probability: 0.3
  walk_speed_m_s: [0.8, 1.5]      # --sequence only
forklifts:
  count: [0, 2]
  distance_m: [3.0, 12.0]
  length_m: [1.9, 2.5]
  width_m: [1.0, 1.25]
  guard_height_m: [2.0, 2.25]
  mast_height_m: [2.0, 2.6]
  fork_height_m: [0.05, 1.2]
  carry_pallet_probability: 0.4
  liveries: [[0.95, 0.72, 0.05], [0.78, 0.1, 0.08], [0.95, 0.45, 0.05], [0.2, 0.45, 0.25],
             [0.25, 0.3, 0.55], [0.6, 0.6, 0.62]]
markers:
  # White-outlined squares with codes like "Q63" (thesis § 4.1 "Data Augmentation").
  count: [1, 3]
  size_m: [0.3, 0.6]
  distance_m: [1.6, 6.0]
  filled_probability: 0.3
  paint_colours: [[0.95, 0.95, 0.93]]
clutter:
  count: [2, 8]
  size_m: [0.25, 1.2]
  distance_m: [1.5, 14.0]
  colours: [[0.7, 0.52, 0.32], [0.2, 0.35, 0.65], [0.15, 0.5, 0.2], [0.6, 0.6, 0.6],
            [0.1, 0.1, 0.1], [0.85, 0.3, 0.1]]
lighting:
  ambient: [0.25, 0.5]
  key: [0.5, 0.9]
  key_elevation_deg: [35.0, 85.0]
  exposure: [0.75, 1.25]
  white_balance: 0.06
  unevenness: [0.0, 0.3]
  specular: [0.0, 0.5]
depth_sensor:
  # Kinect v2 time-of-flight (thesis table 3.1: 0.5-5 m); amplitude = reflectivity·cos/d².
  range_m: [0.5, 5.0]
  noise_floor_m: 0.001
  noise_at_1m_m: 0.0012
  min_amplitude: 0.003
  max_amplitude: 4.0
  grazing_limit_deg: 84.0
  amplitude_variation: 0.35
  flying_pixel_probability: 0.6
  edge_jump_fraction: 0.08
colour_sensor:
  noise_sigma: [1.0, 4.0]
  shot_noise: [0.0, 0.6]
  blur_sigma_px: [0.0, 1.0]       # at 960 px width; scaled with the resolution
  motion_blur_px: [0.0, 3.0]
  vignetting: [0.0, 0.35]
  gamma: 2.2
sequence:
  fps: 10.0
  speed_m_s: [0.4, 1.0]
  sway_m: [0.0, 0.3]
  yaw_sway_deg: [0.0, 6.0]
  sway_period_s: [6.0, 14.0]
