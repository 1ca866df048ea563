# LAS2-H, stage 2 (self-distillation from the frozen stage-1 weights, 50K steps).
base: _stage2.yaml
model:
  name: las2-h
  weights: runs/stage1-h/last.safetensors
batch:
  per_device: 8
loss:
  type: sequence
