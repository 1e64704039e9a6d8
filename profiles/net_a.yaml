# Thesis table A.1 (a): RGB, VGG16 FCN-8s, no L2 normalisation, no CRF (thesis § 4.4.1;
# trained with "full weight transfer", see edgeseg.model.transfer and voc_class_map.yaml).
extends: thesis.yaml
name: net_a
description: Table A.1 (a) — RGB FCN-8s without normalisation, full weight transfer.
model:
  input: rgb
  fusion: none
  score_l2_norm: false
crf:
  enabled: false
