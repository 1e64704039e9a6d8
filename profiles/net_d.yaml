# Thesis table A.1 (d): RGB-HHA, two VGG16 FCN-8s streams, L2-normalised skips, late fusion by
# score sum (thesis § 4.4.3, table 4.5 "VGG16-VGG16").
extends: thesis.yaml
name: net_d
description: Table A.1 (d) — RGB-HHA late fusion, VGG16 + VGG16, L2 normalisation.
encoding:
  channels: hha
model:
  input: rgb_hha
  fusion: late
  depth_backbone: vgg16
  score_l2_norm: true
crf:
  enabled: false
