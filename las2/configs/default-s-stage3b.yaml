# The shipped default LAS2-S, stage 3 continued: the same data, filters and augmentation as
# default-s-stage3.yaml, started from that run's final weights with a fresh one-cycle schedule at the paper's
# peak LR 2e-4 and a new data order. The first stage-3 run's loss was still falling when its schedule ended.
#   LAS2_DATA=../shared/data las2 train las2:default-s-stage3b --out runs/default-s-stage3b
base: default-s-stage3.yaml
seed: 1
steps: 7000
model:
  weights: runs/default-s-stage3/last.safetensors
optim:
  lr: 2.0e-4
