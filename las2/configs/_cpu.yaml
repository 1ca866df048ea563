# Settings for the small CPU presets: fp32, one thread per process (on a busy 2-core machine two OpenMP threads
# per process are many times slower than one; on an idle machine try threads=2), no loader workers, frequent logs.
seed: 0
amp: none
device: cpu
threads: 1
optim:
  lr: 2.0e-4
  weight_decay: 1.0e-5
  pct_start: 0.05
  grad_clip: 1.0
data:
  num_workers: 0
  max_disp: 192
log:
  every: 1
  image_every: 50
  tensorboard: true
  progress: true
checkpoint:
  every: 50
  keep: 2
