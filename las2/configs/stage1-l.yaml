# LAS2-L, stage 1 (synthetic data, 200K steps).
base: _stage1.yaml
model:
  name: las2-l
batch:
  per_device: 8
