# Smoke test of the whole stage-1 pipeline with the real LAS2-S on procedural scenes (no dataset needed):
#   las2 train las2:cpu-smoke --out runs/smoke --max-steps 10
#   las2 train las2:cpu-smoke --out runs/smoke --max-steps 20 --resume   (continues from last.pt)
#   torchrun --nproc_per_node 2 -m las2.cli train las2:cpu-smoke --out runs/smoke2 --max-steps 10   (or 4)
# 96×192 crops of 128×256 renders (disparities up to 64 px), batch 4 split over the processes (batch.per_device
# is not set: 4 on one process, 2 on two, 1 on four), a 300-step one-cycle schedule.
base: _cpu.yaml
stage: 1
steps: 300
model:
  name: las2-s
batch:
  total: 4
data:
  crop: [96, 192]
  train:
    - {name: synthetic, num_samples: 256, height: 128, width: 256, seed: 0}
loss:
  type: final
  aux_weight: 0.0
val:
  every: 100
  max_samples: 4
  datasets:
    - {name: synthetic, label: synthetic-val, num_samples: 4, height: 128, width: 256, seed: 12345}
