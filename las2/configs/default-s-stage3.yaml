# The shipped default LAS2-S, stage 3: the 39 real pairs of $LAS2_DATA/unlabeled with OpenCV SGBM pseudo-labels
# (left-right check τ = 1 px, edge mask, sky mask), loss clamped at τ = 10 px. Label them first:
#   las2 pseudo-label ../shared/data/unlabeled --teacher sgbm --out runs/pseudo/sgbm
#   LAS2_DATA=../shared/data las2 train las2:default-s-stage3 --out runs/default-s-stage3
# 192×384 crops, batch 4, peak LR 4e-4: on a CPU the number of steps is what limits, so crops are small.
# The pairs are rescaled (×0.7–1.4, horizontal stretch ±0.1 octave), flipped upside down with probability 0.1
# and mildly, sometimes asymmetrically, recoloured. A quarter of the batches are fresh procedural scenes with
# exact ground truth (a choice of this preset, not the paper's: it keeps large disparities and sharp
# boundaries supervised, which 39 pairs do not cover).
base: _cpu.yaml
stage: 3
steps: 5000
threads: 2
amp: bf16
model:
  name: las2-s
  weights: runs/default-s-stage2/last.safetensors
batch:
  total: 4
  per_device: 4
optim:
  lr: 4.0e-4
data:
  crop: [192, 384]
  num_workers: 1
  augment:
    scale: [0.7, 1.4]
    stretch: 0.1
    vflip: 0.1
    photometric:
      brightness: [0.8, 1.25]
      contrast: [0.8, 1.25]
      saturation: [0.7, 1.3]
      hue: [-0.03, 0.03]
      gamma: [0.85, 1.2]
      blur_prob: 0.1
      blur_sigma: [0.1, 1.0]
      asymmetric_prob: 0.3
  train:
    - {name: pseudo, pairs: folder, root: "${LAS2_DATA}/unlabeled", labels: runs/pseudo/sgbm, repeat: 300}
    - {name: synthetic, num_samples: 3900, height: 288, width: 576, seed: 2}
loss:
  type: final
  aux_weight: 0.0
  clamp: 10.0
log:
  every: 10
  image_every: 250
checkpoint:
  every: 250
  keep: 2
