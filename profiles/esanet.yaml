# The ESANet sample (shared/realdata/esanet-sample): a Kinect v2 in a living room at ~1.2 m.
# The floor covers only the bottom of the image, a sofa and two walls the rest, so the fit
# searches the bottom 35 % (thesis § 4.1: a manually selected floor region).
extends: thesis.yaml
name: esanet
description: ESANet's Kinect v2 sample frame; floor searched in the bottom of the image.
ground:
  region: [0.0, 0.65, 1.0, 1.0]
  ransac_threshold_m: 0.03
encoding:
  channels: hha
# HHA encoding feeds the two-stream RGB-HHA net (thesis table A.1 (d): late fusion).
model:
  input: rgb_hha
  fusion: late
