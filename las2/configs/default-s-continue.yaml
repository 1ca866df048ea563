# Continue training the shipped LAS2-S (las2/assets/las2_s.safetensors) with stage 3 on every real pair of
# $LAS2_DATA/unlabeled: one command, on a fresh checkout. SGBM pseudo-labels (left-right check τ = 1 px, edge mask,
# sky mask) are written into runs/pseudo/sgbm-unlabeled first if that folder does not label every pair yet.
#   LAS2_DATA=../shared/data las2 train las2:default-s-continue --out runs/default-s-continue
#   python -m las2.train.release runs/default-s-continue/last.safetensors las2/assets/las2_s.safetensors --model las2-s
# Same recipe as las2:default-s-stage3 (192×384 crops, batch 4, loss clamped at τ = 10 px, a quarter of the batches
# fresh procedural scenes) with a fresh one-cycle schedule at the paper's peak LR 2e-4, a new data order, and
# channels-last memory (faster bf16 convolutions on the CPU, same loss). Change `seed` for every new run.
# It also keeps a weight average (ema.decay 0.999, about the last 1000 steps) in runs/.../ema.safetensors, to
# compare with last.safetensors on real pairs before releasing either (release the average with --ema).
base: default-s-stage3.yaml
seed: 3
steps: 2600
model:
  weights: shipped
  channels_last: true
optim:
  lr: 2.0e-4
data:
  train:
    - {name: pseudo, pairs: folder, root: "${LAS2_DATA}/unlabeled", labels: runs/pseudo/sgbm-unlabeled, teacher: sgbm, cache: true, repeat: 120}
    - {name: synthetic, num_samples: 3800, height: 288, width: 576, seed: 5}
ema:
  decay: 0.999
checkpoint:
  every: 500
  keep: 10
