# LAS2-L, stage 3 (real data with pseudo-labels, clamped loss, 200K steps).
base: _stage3.yaml
model:
  name: las2-l
  weights: runs/stage2-l/last.safetensors
batch:
  per_device: 8
loss:
  type: final
