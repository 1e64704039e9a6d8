# The thesis network as wide as one CPU core trains in 90 minutes (issue 11): VGG16 FCN-8s RGB-H
# + CRF-RNN with the ORIGINAL 7x7 fc6 (the layer the compression literature and the thesis's
# future work are about; `edgeseg export --variant fc6-reduced` derives the 3x3 x 1024-style fc6
# from it by decimation), at 3/8 width (fc6 7x7 x 1536, 18.9 M parameters, 76 MB in FP32).
# Why 3/8 (measured here, AMD EPYC without AVX-512/AMX, torch 2.13, 1 thread, one Adam step of
# 4 crops of 256x144, BatchNorm on, stage rgb, an idle core): 1/4 width 0.50 s, 3/8 1.27 s,
# 1/2 1.9-2.8 s per step; full width is ~4 s on 2 threads. On the shared development VM (2 cores,
# 6 engineers, two trainings) the run took 3-4 s per step at 3/8 including the data pipeline,
# so 90 minutes held 500 + 350 + 80 steps (11 % of the edge recipe's 8600; 66 minutes, val mIU
# 0.647, test 0.676). At 1/2 width (about twice the step time) they hold under 500 steps, too
# few to train VGG16 from scratch through three stages; full width under 150. bf16 autocast
# did not help on that CPU: without AMX / AVX512-BF16 a bf16 step is ~20x slower than FP32
# (docs/export.md); `bf16: auto` below turns it on only where the CPU has native bf16 and it
# measures faster (issue 18). Everything else is the edge recipe (BatchNorm, Adam, 320x180 frames, an
# unbalanced last stage), with shorter stages.
# (one level of `extends` only, so edge.yaml's departures are repeated here, each explained there.)
extends: thesis.yaml
name: thesis_cpu
description: Thesis network (original 7x7 fc6) at 3/8 width, BatchNorm, 320x180; 90 min on one core.
data:
  resolution: [320, 180]
model:
  fc6: original
  fc6_dilation: 1
  width_multiplier: 0.375
  norm: batch
  score_scale_init: [10.0, 2.0, 2.0]
crf:
  theta_alpha_px: 27.0
  theta_gamma_px: 1.0
  downsample: 4
train:
  optimizer: adam
  weight_decay: 0.0001
  batch_size: 4
  accumulate_steps: 1
  crop_size: [256, 144]
  val_max_frames: 20
  rgb: {iterations: 500, learning_rate: 0.002}
  rgbh: {iterations: 350, learning_rate: 0.001}
  crf: {iterations: 80, learning_rate: 0.0002, balance: false}
  validate_every: 200
  checkpoint_every: 100
  # Speed levers (issue 18, docs/training.md "Training speed"): each measured at the start of a
  # stage and kept only where it is faster on the CPU at hand; bf16 only with AVX512_BF16 / AMX.
  num_workers: auto
  data_cache: auto
  channels_last: auto
  bf16: auto
  fused_optimizer: auto
compress:
  # The fine-tuning's compute levers, measured on the machine that compresses (not the
  # checkpoint's train levers, which are the training machine's); QAT keeps them off.
  channels_last: auto
  bf16: auto
