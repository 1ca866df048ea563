# LAS2-L, stage 2 (self-distillation from the frozen stage-1 weights, 50K steps).
base: _stage2.yaml
model:
  name: las2-l
  weights: runs/stage1-l/last.safetensors
batch:
  per_device: 8
loss:
  type: final
