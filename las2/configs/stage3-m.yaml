# LAS2-M, stage 3 (real data with pseudo-labels, clamped loss, 200K steps).
base: _stage3.yaml
model:
  name: las2-m
  weights: runs/stage2-m/last.safetensors
batch:
  per_device: 16
loss:
  type: final
