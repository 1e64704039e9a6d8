# Thesis table A.1 (e): RGB-HHA late fusion, VGG16 for colour and AlexNet (FCN-32s) for HHA,
# no normalisation (thesis § 4.4.3, table 4.5 "VGG16-Alex").
extends: thesis.yaml
name: net_e
description: Table A.1 (e) — RGB-HHA late fusion, VGG16 + AlexNet, no normalisation.
encoding:
  channels: hha
model:
  input: rgb_hha
  fusion: late
  depth_backbone: alexnet
  score_l2_norm: false
crf:
  enabled: false
