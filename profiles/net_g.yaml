# Thesis table A.1 (g): (f) with each fc7 L2-normalised before concatenation, learned scale
# initialised 10 (thesis § 4.4.3, table 4.6 "w L2-normalization").
extends: thesis.yaml
name: net_g
description: Table A.1 (g) — RGB-HHA early fusion with L2-normalised fc7 features.
encoding:
  channels: hha
model:
  input: rgb_hha
  fusion: early
  score_l2_norm: false
  fc7_l2_norm: true
  fc7_scale_init: 10.0
crf:
  enabled: false
