# Stage 1 with TinyStereoNet (las2.train.tiny_model, the "other architecture" demo) at 64×128: seconds per run.
base: _cpu.yaml
stage: 1
steps: 200
model:
  name: tiny
batch:
  total: 4
  per_device: 2
optim:
  lr: 2.0e-3
  pct_start: 0.1
data:
  crop: [64, 128]
  train:
    - {name: synthetic, num_samples: 64, height: 64, width: 128, seed: 0}
checkpoint:
  every: 20
