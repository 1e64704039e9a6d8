# Small and fast, for tests: fewer RANSAC hypotheses and a smaller normal window.
extends: thesis.yaml
name: tiny
description: Test profile; the thesis recipe with cheaper settings.
ground:
  ransac_iterations: 64
  ransac_sample_points: 1024
  min_inliers: 50
encoding:
  channels: hha
  normal_window_px: 5
