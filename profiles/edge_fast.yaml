# The training-throughput recipe (issue 18; docs/training.md "Training speed"): edge_dr's network,
# data and augmentation, trained RGB-H from the first step (no RGB-only stage: from scratch that
# stage teaches the net to lean on colour), with a warm-up + cosine (one-cycle) schedule,
# progressive crops (small crops early, the full crop for the last third), an EMA of the weights
# for validation and export, and the loop's speed levers on `auto` (each measured at the start
# of a stage and kept only where it is faster on the CPU at hand: edgeseg.train.levers).
# Stage lengths: what fits 15 minutes of wall time on the 2-core development VM.
# Profiles extend one level only, so edge_dr.yaml's settings are repeated here.
extends: thesis.yaml
name: edge_fast
description: Edge network, RGB-H from the start, one-cycle, progressive crops, EMA, auto levers.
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
  stages: [rgbh, crf]
  optimizer: adam
  weight_decay: 0.0001
  batch_size: 4
  accumulate_steps: 1
  crop_size: [256, 144]
  crop_schedule: [[0.35, 128, 72], [0.65, 192, 108]]
  lr_schedule: cosine
  warmup_steps: 100
  ema_decay: 0.995
  validate_every: 250
  val_max_frames: 20
  checkpoint_every: 50
  rgbh: {iterations: 6000, learning_rate: 0.002}
  crf: {iterations: 600, learning_rate: 0.0002, balance: false}
  crf_lr_multiplier: 50.0
  num_workers: auto
  data_cache: auto
  channels_last: auto
  bf16: auto
  fused_optimizer: auto
compress:
  # Structured pruning leaves the 16- and 32-filter blocks (full and half resolution) whole:
  # pruning them removed 13 % of the MACs for 3 % of the INT8 time and cost accuracy
  # (docs/export.md, "Thin layers").
  min_filters: 32
  # The fine-tuning's compute levers, measured on the machine that compresses (not the
  # checkpoint's train levers, which are the training machine's); QAT keeps them off.
  channels_last: auto
  bf16: auto
