# LAS2-H, stage 1: initialised from LAS2-M (its fnet and cost_agg, which H shares key for key), with that base
# frozen (no gradient, BatchNorm statistics fixed) for the first 100K of the 200K steps. Loss: the sequence loss
# smooth-L1(initial) + Σ_k 0.9^(n−k)·L1(D_k) over the 4 iterations.
base: _stage1.yaml
model:
  name: las2-h
  init_from: runs/stage1-m/last.safetensors   # or the official LAS2_M.pth: model.init_from=/path/LAS2_M.pth
  freeze: [fnet, cost_agg]
  freeze_steps: 100000
batch:
  per_device: 8
loss:
  type: sequence
