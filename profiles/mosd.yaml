# The mOSD tabletop captures (shared/realdata/mosd): a Kinect looking down at a table.
# The "ground" is the table top; the camera looks down at it, so the expected up-normal
# points back up towards the camera (y down, z forward in the camera frame).
extends: thesis.yaml
name: mosd
description: Tabletop Kinect frames of the mOSD set; table plane as the ground.
ground:
  ransac_threshold_m: 0.01
  expected_normal: [0.0, -0.7, -0.7]
  max_tilt_deg: 40.0
  camera_height_range_m: [0.3, 2.0]
encoding:
  channels: hha
  height_range_m: [0.0, 0.5]
# HHA encoding feeds the two-stream RGB-HHA net (thesis table A.1 (d): late fusion).
model:
  input: rgb_hha
  fusion: late
