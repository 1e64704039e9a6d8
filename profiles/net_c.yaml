# Thesis table A.1 (c): (b) + CRF-RNN (thesis § 4.4.2).
extends: thesis.yaml
name: net_c
description: Table A.1 (c) — RGB FCN-8s, L2 normalisation, CRF.
model:
  input: rgb
  fusion: none
  score_l2_norm: true
crf:
  enabled: true
