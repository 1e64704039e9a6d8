# An edge profile that trains on 2 CPU cores: the thesis's graph (VGG16 FCN-8s, L2-normalised
# score fusion, RGB-H early fusion, CRF-RNN) at 1/4 width with the reduced 3x3 x 1024 fc6, on
# 320x180 frames, trained from scratch. Departures from the thesis, because there are no
# ImageNet weights to fine-tune (measured in docs/training.md): BatchNorm after every
# convolution, Adam instead of SGD, smaller score scales, an unbalanced last stage. The
# default model (edgeseg/pretrained/, 81 minutes on one core) was trained with this profile.
extends: thesis.yaml
name: edge
description: Thesis network at 1/4 width, reduced fc6, BatchNorm, 320x180 frames; trains on a CPU.
data:
  resolution: [320, 180]
model:
  fc6: reduced
  fc6_dilation: 3
  width_multiplier: 0.25
  norm: batch
  # The thesis's 100/10/10 suit pretrained features; from scratch they give logits of ±40
  # and losses of 10–26 at the first step.
  score_scale_init: [10.0, 2.0, 2.0]
# The thesis's kernels are in pixels of 960x540 frames; these are the same at 320x180.
crf:
  theta_alpha_px: 27.0
  theta_gamma_px: 1.0
  downsample: 4
train:
  optimizer: adam
  weight_decay: 0.0001
  rgb: {iterations: 4000, learning_rate: 0.002}
  rgbh: {iterations: 4000, learning_rate: 0.001}
  # The last stage sees the natural class frequencies: ignore-label subsampling (keeping 20 %
  # of ground and 15 % of void) teaches the net to over-predict the rare classes (high PA, low
  # IU); 600 unbalanced steps with the CRF recalibrate it (docs/training.md, docs/results.md).
  crf: {iterations: 600, learning_rate: 0.0002, balance: false}
  batch_size: 4
  accumulate_steps: 1
  crop_size: [256, 144]
  validate_every: 250
  val_max_frames: 20
  checkpoint_every: 50
  # Speed levers (issue 18, docs/training.md "Training speed"): each measured at the start of a
  # stage and kept only where it is faster on the CPU at hand; bf16 only with AVX512_BF16 / AMX.
  num_workers: auto
  data_cache: auto
  channels_last: auto
  bf16: auto
  fused_optimizer: auto
  # Augment the crop, not the whole frame (a recipe key: it changes the samples): with the
  # levers it is the recipe that trained issue 18's time-to-accuracy runs, 1.6-2.4x faster to
  # the same validation mIU as edge_dr without them (docs/training.md "Training speed").
  augment_crop_only: true
compress:
  # Structured pruning leaves the 16- and 32-filter blocks (full and half resolution) whole:
  # pruning them removed 13 % of the MACs for 3 % of the INT8 time and cost accuracy
  # (docs/export.md, "Thin layers").
  min_filters: 32
  # The fine-tuning's compute levers, measured on the machine that compresses (not the
  # checkpoint's train levers, which are the training machine's); QAT keeps them off.
  channels_last: auto
  bf16: auto
