# LAS2-S, stage 3 (real data with pseudo-labels, clamped loss, 200K steps).
base: _stage3.yaml
model:
  name: las2-s
  weights: runs/stage2-s/last.safetensors
batch:
  per_device: 16
loss:
  type: final
