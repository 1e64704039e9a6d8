# Thesis table A.1 (h): RGB-H early fusion — H average-pooled to each classifier's stride and
# concatenated at every stage (fig. 4.14) — with L2-normalised score fusion; no CRF.
extends: thesis.yaml
name: net_h
description: Table A.1 (h) — RGB-H early fusion, L2 normalisation, no CRF.
model:
  input: rgb_h
  fusion: early
  score_l2_norm: true
crf:
  enabled: false
