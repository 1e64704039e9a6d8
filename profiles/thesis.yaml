# The thesis recipe (Kolb 2016; sections named as "thesis § N").
# Sections fill in as issues land: classes, ground, encoding today; model, train, export later.
name: thesis
description: >-
  VGG16 FCN-8s RGB-H + CRF-RNN on 6 warehouse classes; Kinect v2 on a trolley, height over a
  static RANSAC ground plane mapped from [0, 5] m to 8 bit (thesis § 4.1).
classes:
  names: [ground, pallet, person, forklift, marker, void]
  ignore_index: 255
ground:
  # thesis § 4.1: RANSAC on a floor region, estimated once per sequence (static camera mount).
  ransac_threshold_m: 0.02
  ransac_iterations: 256
  ransac_sample_points: 4096
  refine_iterations: 2
  seed: 0
  region: null
  # Camera mount prior: camera frame (y down), floor normal pointing up towards the camera.
  expected_normal: [0.0, -1.0, 0.0]
  max_tilt_deg: 35.0
  camera_height_range_m: [0.3, 3.0]
  min_inlier_fraction: 0.05
  min_inliers: 500
  reestimate_every_frames: 0
  reestimate_below_inlier_fraction: 0.0
encoding:
  channels: h
  height_range_m: [0.0, 5.0]
  disparity_bf: 120.0
  disparity_range: [9.0, 60.0]
  angle_range_deg: [0.0, 180.0]
  normal_window_px: 9
  normal_max_depth_change: 0.05
  normal_step_px: 2
  inpaint_scale: 0.25
  inpaint_radius_px: 3.0
  rgb_mean: [123.68, 116.779, 103.939]
  depth_mean: [127.5, 127.5, 127.5]
