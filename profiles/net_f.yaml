# Thesis table A.1 (f): RGB-HHA early fusion — fc7 of two VGG16 streams concatenated (8192
# channels) under one classifier, colour skips; no normalisation (thesis § 4.4.3, table 4.6).
extends: thesis.yaml
name: net_f
description: Table A.1 (f) — RGB-HHA early fusion by fc7 concatenation, no normalisation.
encoding:
  channels: hha
model:
  input: rgb_hha
  fusion: early
  score_l2_norm: false
  fc7_l2_norm: false
crf:
  enabled: false
