# LAS2-H, stage 3 (real data with pseudo-labels, clamped loss, 200K steps).
base: _stage3.yaml
model:
  name: las2-h
  weights: runs/stage2-h/last.safetensors
batch:
  per_device: 8
loss:
  type: sequence
