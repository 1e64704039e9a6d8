# Fine-tuning the default model (edgeseg/pretrained/edge_rgbh_crf.pt) on a few hundred — or a
# few dozen — labelled frames of one's own robot (docs/real-data.md):
#   edgeseg train --profile finetune --init edgeseg/pretrained/edge_rgbh_crf.pt --data REAL --out RUN
# One short end-to-end stage (FCN + CRF-RNN) at a tenth of edge.yaml's first learning rate,
# on the natural class frequencies (no ignore-label subsampling: a small real set is the
# distribution the robot sees). The network, CRF and input size must be the checkpoint's:
# profiles extend one level only, so edge.yaml's settings are repeated here
# (tests/test_annotate_import.py checks they still match).
extends: thesis.yaml
name: finetune
description: Short end-to-end fine-tuning of the default edge model on a small labelled set.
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
train:
  stages: [crf]
  optimizer: adam
  weight_decay: 0.0001
  crf: {iterations: 300, learning_rate: 0.0002, balance: false}
  batch_size: 4
  accumulate_steps: 1
  crop_size: [256, 144]
  validate_every: 100
  val_max_frames: 10
  checkpoint_every: 50
compress:
  # As edge.yaml: structured pruning leaves the thin 16- and 32-filter blocks whole
  # (docs/export.md, "Thin layers").
  min_filters: 32
  # As edge.yaml: the fine-tuning's compute levers measured on the machine that compresses.
  channels_last: auto
  bf16: auto
