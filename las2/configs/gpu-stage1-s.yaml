# Stage 1 of LAS2-S on one GPU machine (one GPU, 16 CPU cores) in a fixed time slot: procedural scenes rendered on
# the machine's cores while the GPU trains in bf16 at a large batch. Run it through scripts/gpu_stage1.sh, which
# caps the wall time (--max-minutes) and leaves a resumable last.pt; stage 2/3 then continue on any machine, e.g.
#   las2 train las2:default-s-continue model.weights=OUT/run/last.safetensors
# 192×384 crops of 256×512 renders (disparities up to 171 px): on a CPU smaller crops and more steps learned
# matching far better than larger crops in the same time; on the GPU the batch is what grows.
base: _recipe.yaml
stage: 1
steps: 3000
seed: 11
amp: bf16
device: cuda
model:
  name: las2-s
  channels_last: true
batch:
  total: 32
  per_device: 32
optim:
  lr: 4.0e-4
  pct_start: 0.05
data:
  crop: [192, 384]
  num_workers: 14
  augment:
    scale: [0.8, 1.25]
    vflip: 0.1
  train:
    - {name: synthetic, num_samples: 200000, height: 256, width: 512, seed: 11, hard_cases: true}
    - {name: sceneflow, root: "${LAS2_DATA}/SceneFlow", repeat: 200}
loss:
  type: final
  aux_weight: 0.0
log:
  every: 25
  image_every: 0
  progress: false
checkpoint:
  every: 500
  keep: 2
val:
  every: 1000
  max_samples: 8
  datasets:
    - {name: synthetic, label: synthetic-val, num_samples: 8, height: 256, width: 512, seed: 12345}
