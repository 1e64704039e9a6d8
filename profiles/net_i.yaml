# Thesis table A.1 (i), the final approach (thesis § 4.5): (h) + CRF-RNN. Same as thesis.yaml.
extends: thesis.yaml
name: net_i
description: Table A.1 (i) — RGB-H early fusion, L2 normalisation, CRF (final approach).
model:
  input: rgb_h
  fusion: early
  score_l2_norm: true
crf:
  enabled: true
