# The shipped default LAS2-S (las2/assets/), stage 1 on this 2-core CPU: procedural scenes (las2.data.synthetic)
# plus the FlyingThings3D frame of $LAS2_DATA/SceneFlow if present (repeat it with data.train.1.repeat).
#   LAS2_DATA=../shared/data las2 train las2:default-s-stage1 --out runs/default-s-stage1
# 256×512 crops of 288×576 renders (disparities up to 144 px), batch 4, 1000 steps. bf16 autocast: on a CPU with
# AMX (Xeon 4th gen+) a step is about 1.7× faster than fp32 (weights and optimiser stay fp32); use amp=none elsewhere.
base: _cpu.yaml
stage: 1
steps: 1000
threads: 2
amp: bf16
model:
  name: las2-s
batch:
  total: 4
  per_device: 4
optim:
  lr: 4.0e-4
data:
  crop: [256, 512]
  num_workers: 1   # renders the next batch while the two compute threads train
  train:
    - {name: synthetic, num_samples: 4000, height: 288, width: 576, seed: 0}
    - {name: sceneflow, root: "${LAS2_DATA}/SceneFlow", repeat: 40}
loss:
  type: final
  aux_weight: 0.0
log:
  every: 10
  image_every: 250
checkpoint:
  every: 100
  keep: 2
val:
  every: 250
  max_samples: 4
  datasets:
    - {name: synthetic, label: synthetic-val, num_samples: 4, height: 288, width: 576, seed: 12345}
