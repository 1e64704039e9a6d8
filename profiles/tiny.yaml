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
data:
  frames: 8
  resolution: [160, 90]
augment:
  cut_paste_max_objects: 1
  marker_max_count: 1
# A thin network of the same graph (1/32 of VGG16's channels); tiny's encoding is HHA, so the
# model is the RGB-HHA late-fusion net (config d) with the CRF on top.
model:
  input: rgb_hha
  fusion: late
  width_multiplier: 0.03125
# Fewer mean-field iterations keep CPU tests fast; the algorithm is the thesis's.
crf:
  iterations_train: 2
  iterations_infer: 3
# Seconds-long training for tests: tiny's net is the HHA late-fusion one, which has no RGB → RGB-H
# transplant, so its chain is rgbh → crf (see docs/training.md).
train:
  stages: [rgbh, crf]
  rgb: {iterations: 4, learning_rate: 0.001}
  rgbh: {iterations: 4, learning_rate: 0.001}
  crf: {iterations: 2, learning_rate: 0.0001}
  accumulate_steps: 2
  crop_size: [64, 48]
  validate_every: 0
  val_max_frames: 2
  checkpoint_every: 0
