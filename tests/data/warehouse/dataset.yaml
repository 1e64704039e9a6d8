format: edgeseg-rgbd
format_version: 1
generator:
  name: edgeseg synth
  edgeseg_version: 0.1.0
  generator_version: 1
  seed: 777
  frames: 6
  resolution: [320, 180]
  sequence: false
  fps: null
classes:
  names: [ground, pallet, person, forklift, marker, void]
  ignore_index: 255
  colours:
  - [128, 64, 128]
  - [255, 160, 0]
  - [220, 20, 60]
  - [0, 90, 230]
  - [0, 240, 240]
  - [40, 40, 40]
depth_scale_m: 0.001
intrinsics: {fx: 180.2283333333333, fy: 180.2283333333333, cx: 159.5, cy: 89.5, width: 320, height: 180}
splits:
  test: ['000000', '000001', '000002', '000003', '000004', '000005']
class_pixels:
  test: [103686, 36574, 10333, 30902, 2174, 161931]
  all: [103686, 36574, 10333, 30902, 2174, 161931]
class_frequencies:
  test: {ground: 0.300017, pallet: 0.105828, person: 0.029899, forklift: 0.089416, marker: 0.006291, void: 0.46855}
  all: {ground: 0.300017, pallet: 0.105828, person: 0.029899, forklift: 0.089416, marker: 0.006291, void: 0.46855}
scene:
  name: warehouse
  description: Pallet-rack aisles and open halls with pallets, people, forklifts and floor markers.
  camera:
    fx: 1081.37
    fy: 1081.37
    cx: 959.5
    cy: 539.5
    width: 1920
    height: 1080
    height_m: [1.0, 1.5]
    pitch_deg: [8.0, 22.0]
    yaw_deg: [-20.0, 20.0]
    roll_deg: [-1.5, 1.5]
    lateral_fraction: [-0.5, 0.5]
    jitter_height_m: 0.01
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
    upright_colours:
    - [0.1, 0.25, 0.6]
    - [0.55, 0.55, 0.58]
    - [0.2, 0.2, 0.22]
    beam_colours:
    - [0.95, 0.45, 0.05]
    - [0.9, 0.6, 0.1]
    - [0.75, 0.15, 0.1]
    wall_colours:
    - [0.85, 0.85, 0.82]
    - [0.7, 0.72, 0.75]
    - [0.6, 0.65, 0.6]
    - [0.8, 0.78, 0.7]
    ceiling_colours:
    - [0.75, 0.75, 0.78]
    - [0.5, 0.52, 0.55]
  floor:
    colours:
    - [0.55, 0.55, 0.53]
    - [0.62, 0.6, 0.56]
    - [0.45, 0.46, 0.47]
    - [0.5, 0.52, 0.5]
    texture_contrast: [0.06, 0.18]
    stain_strength: [0.0, 0.35]
    lane_probability: 0.8
    lane_colours:
    - [0.95, 0.8, 0.1]
    - [0.92, 0.92, 0.9]
    lane_width_m: [0.08, 0.15]
    gloss: [0.0, 0.4]
  pallets:
    count: [1, 5]
    stack_size: [1, 4]
    loaded_probability: 0.4
    load_height_m: [0.3, 1.3]
    distance_m: [1.6, 9.0]
    wood_colours:
    - [0.78, 0.62, 0.42]
    - [0.7, 0.55, 0.36]
    - [0.55, 0.5, 0.45]
    - [0.82, 0.7, 0.5]
    load_colours:
    - [0.7, 0.52, 0.32]
    - [0.6, 0.45, 0.3]
    - [0.85, 0.85, 0.88]
    - [0.3, 0.45, 0.7]
    - [0.8, 0.2, 0.15]
  persons:
    count: [0, 4]
    height_m: [1.55, 1.95]
    distance_m: [1.8, 9.0]
    stride: [0.0, 1.0]
    hivis_probability: 0.5
    hivis_colours:
    - [0.95, 0.95, 0.1]
    - [1.0, 0.55, 0.05]
    clothing_colours:
    - [0.15, 0.18, 0.3]
    - [0.1, 0.1, 0.1]
    - [0.35, 0.35, 0.38]
    - [0.5, 0.15, 0.1]
    - [0.2, 0.35, 0.2]
    - [0.75, 0.75, 0.72]
    skin_colours:
    - [0.95, 0.78, 0.65]
    - [0.8, 0.6, 0.45]
    - [0.55, 0.38, 0.26]
    - [0.35, 0.24, 0.17]
    helmet_probability: 0.3
    walk_speed_m_s: [0.8, 1.5]
  forklifts:
    count: [0, 2]
    distance_m: [3.0, 12.0]
    length_m: [1.9, 2.5]
    width_m: [1.0, 1.25]
    guard_height_m: [2.0, 2.25]
    mast_height_m: [2.0, 2.6]
    fork_height_m: [0.05, 1.2]
    carry_pallet_probability: 0.4
    liveries:
    - [0.95, 0.72, 0.05]
    - [0.78, 0.1, 0.08]
    - [0.95, 0.45, 0.05]
    - [0.2, 0.45, 0.25]
    - [0.25, 0.3, 0.55]
    - [0.6, 0.6, 0.62]
  markers:
    count: [1, 3]
    size_m: [0.3, 0.6]
    distance_m: [1.6, 6.0]
    filled_probability: 0.3
    paint_colours:
    - [0.95, 0.95, 0.93]
  clutter:
    count: [2, 8]
    size_m: [0.25, 1.2]
    distance_m: [1.5, 14.0]
    colours:
    - [0.7, 0.52, 0.32]
    - [0.2, 0.35, 0.65]
    - [0.15, 0.5, 0.2]
    - [0.6, 0.6, 0.6]
    - [0.1, 0.1, 0.1]
    - [0.85, 0.3, 0.1]
  lighting:
    ambient: [0.25, 0.5]
    key: [0.5, 0.9]
    key_elevation_deg: [35.0, 85.0]
    exposure: [0.75, 1.25]
    white_balance: 0.06
    unevenness: [0.0, 0.3]
    specular: [0.0, 0.5]
  depth_sensor:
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
    blur_sigma_px: [0.0, 1.0]
    motion_blur_px: [0.0, 3.0]
    vignetting: [0.0, 0.35]
    gamma: 2.2
  sequence:
    fps: 10.0
    speed_m_s: [0.4, 1.0]
    sway_m: [0.0, 0.3]
    yaw_sway_deg: [0.0, 6.0]
    sway_period_s: [6.0, 14.0]
frames:
- name: '000000'
  rgb: rgb/000000.png
  depth: depth/000000.png
  label: label/000000.png
  split: test
  ground_plane: [-0.008338049, -0.961568866, -0.27443723, 1.165209268]
  timestamp_s: null
  class_pixels: [15754, 8048, 521, 2003, 1413, 29861]
- name: '000001'
  rgb: rgb/000001.png
  depth: depth/000001.png
  label: label/000001.png
  split: test
  ground_plane: [0.023834874, -0.983634654, -0.17859106, 1.474087277]
  timestamp_s: null
  class_pixels: [11540, 7220, 0, 5383, 269, 33188]
- name: '000002'
  rgb: rgb/000002.png
  depth: depth/000002.png
  label: label/000002.png
  split: test
  ground_plane: [-0.028377722, -0.968663467, -0.246750467, 1.254733532]
  timestamp_s: null
  class_pixels: [18677, 6556, 0, 2301, 202, 29864]
- name: '000003'
  rgb: rgb/000003.png
  depth: depth/000003.png
  label: label/000003.png
  split: test
  ground_plane: [0.023607079, -0.983887407, -0.177223804, 1.169160783]
  timestamp_s: null
  class_pixels: [10719, 6365, 7960, 2376, 157, 30023]
- name: '000004'
  rgb: rgb/000004.png
  depth: depth/000004.png
  label: label/000004.png
  split: test
  ground_plane: [-0.009718484, -0.943324649, -0.331729042, 1.403336829]
  timestamp_s: null
  class_pixels: [30477, 631, 1514, 7388, 132, 17458]
- name: '000005'
  rgb: rgb/000005.png
  depth: depth/000005.png
  label: label/000005.png
  split: test
  ground_plane: [0.011960806, -0.966191633, -0.25754741, 1.023676811]
  timestamp_s: null
  class_pixels: [16519, 7754, 338, 11451, 1, 21537]
