# An edge profile that trains on 2 CPU cores: the thesis's graph (VGG16 FCN-8s, L2-normalised
# score fusion, RGB-H early fusion, CRF-RNN) at 1/8 width with the reduced 3x3 x 1024 fc6, on
# 320x180 frames. See docs/training.md.
extends: thesis.yaml
name: edge
description: Thesis network at 1/8 width, reduced fc6, 320x180 frames; trains on a CPU.
data:
  resolution: [320, 180]
model:
  fc6: reduced
  fc6_dilation: 3
  width_multiplier: 0.125
train:
  rgb: {iterations: 300, learning_rate: 0.01}
  rgbh: {iterations: 150, learning_rate: 0.005}
  crf: {iterations: 80, learning_rate: 0.001}
  accumulate_steps: 2
  crop_size: [256, 144]
  validate_every: 50
  val_max_frames: 12
  checkpoint_every: 50
