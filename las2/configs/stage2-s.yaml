# LAS2-S, stage 2 (self-distillation from the frozen stage-1 weights, 50K steps).
base: _stage2.yaml
model:
  name: las2-s
  weights: runs/stage1-s/last.safetensors
batch:
  per_device: 16
loss:
  type: final
