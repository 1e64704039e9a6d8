# Thesis table A.1 (b): RGB FCN-8s with L2-normalised score fusion (thesis § 4.4.1, fig. 4.8).
extends: thesis.yaml
name: net_b
description: Table A.1 (b) — RGB FCN-8s with L2-normalised score fusion.
model:
  input: rgb
  fusion: none
  score_l2_norm: true
crf:
  enabled: false
