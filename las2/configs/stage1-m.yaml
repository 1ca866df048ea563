# LAS2-M, stage 1 (synthetic data, 200K steps).
base: _stage1.yaml
model:
  name: las2-m
batch:
  per_device: 16
