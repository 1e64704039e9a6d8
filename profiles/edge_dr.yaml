# Issue 14's recipe (not the shipped default; docs/results.md): profiles/edge.yaml trained on
# the domain-randomised scene family (profiles/scenes/randomized.yaml) with augmentations that
# break colour shortcuts (full hue rotation, strong saturation changes, grayscale, blur, noise,
# JPEG artefacts, colour dropout so the net has to use H) and wider scale augmentation, and a
# CRF-RNN whose parameters train at 50x the stage's learning rate (they sat at their Potts
# initialisation before).
# Stage lengths: what fitted 75 minutes on one shared core (1800 + 1450 + 450 steps ran in 61
# minutes of training time, docs/results.md "issue 14"). The model trained with it was NOT shipped:
# it lost to the old default on the held-out and camera-shift scenes (docs/results.md).
# Profiles extend one level only, so edge.yaml's settings are repeated here (thesis.yaml below).
extends: thesis.yaml
name: edge_dr
description: Edge profile with colour-shortcut augmentation and a learning CRF; for randomised data.
data:
  resolution: [320, 180]
model:
  fc6: reduced
  fc6_dilation: 3
  width_multiplier: 0.25
  norm: batch
  score_scale_init: [10.0, 2.0, 2.0]
crf:
  theta_alpha_px: 27.0
  theta_gamma_px: 1.0
  downsample: 4
augment:
  scale_range: [0.6, 1.6]
  brightness: 0.35
  contrast: 0.35
  saturation: 0.6
  hue_deg: 180.0
  grayscale_probability: 0.15
  blur_probability: 0.25
  blur_sigma_px: [0.4, 1.4]
  noise_probability: 0.3
  noise_sigma: [2.0, 12.0]
  jpeg_probability: 0.3
  jpeg_quality: [25, 85]
  colour_dropout_probability: 0.1
train:
  optimizer: adam
  weight_decay: 0.0001
  batch_size: 4
  accumulate_steps: 1
  crop_size: [256, 144]
  validate_every: 250
  val_max_frames: 20
  checkpoint_every: 50
  rgb: {iterations: 1800, learning_rate: 0.002}
  rgbh: {iterations: 1450, learning_rate: 0.001}
  crf: {iterations: 450, learning_rate: 0.0002, balance: false}
  crf_lr_multiplier: 50.0
compress:
  # Structured pruning leaves the 16- and 32-filter blocks (full and half resolution) whole:
  # pruning them removed 13 % of the MACs for 3 % of the INT8 time and cost accuracy
  # (docs/export.md, "Thin layers").
  min_filters: 32
  # The fine-tuning's compute levers, measured on the machine that compresses (not the
  # checkpoint's train levers, which are the training machine's); QAT keeps them off.
  channels_last: auto
  bf16: auto
