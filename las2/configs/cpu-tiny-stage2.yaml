# Stage 2 (self-distillation) with TinyStereoNet: set model.weights to a stage-1 result, e.g.
#   las2 train las2:cpu-tiny-stage2 model.weights=runs/tiny1/last.safetensors --out runs/tiny2
base: cpu-tiny-stage1.yaml
stage: 2
steps: 100
optim:
  lr: 5.0e-4
data:
  perturb: {}
teacher:
  mode: fixed
loss:
  disparity_weight: 1.0
  feature_weight: 1.0
