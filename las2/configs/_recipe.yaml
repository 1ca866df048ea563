# The LAS2 training recipe shared by every stage and variant (paper): AdamW, one-cycle learning-rate schedule
# with peak 2e-4, total batch 128 (= batch.per_device × processes × gradient accumulation; the accumulation is
# derived at start-up), 384×768 crops, maximum disparity 192 px.
# Choices of this implementation that the paper does not state: weight decay 1e-5, warm-up over the first 1 %
# of the steps from lr/25, linear annealing to lr/25/1e4, gradient-norm clipping at 1.0, bf16 autocast on CUDA.
# Dataset roots use $LAS2_DATA (export LAS2_DATA=/path/to/datasets), or override data.train.N.root=...
seed: 0
amp: bf16
device: auto
optim:
  lr: 2.0e-4
  weight_decay: 1.0e-5
  betas: [0.9, 0.999]
  eps: 1.0e-8
  pct_start: 0.01
  div_factor: 25.0
  final_div_factor: 10000.0
  anneal: linear
  grad_clip: 1.0
batch:
  total: 128
  per_device: 16
data:
  crop: [384, 768]
  max_disp: 192
  num_workers: 8
loss:
  type: final
  aux_weight: 0.0   # the paper supervises only the final full-resolution disparity of S/M/L
  gamma: 0.9
log:
  every: 50
  image_every: 2000
  tensorboard: true
  progress: true
checkpoint:
  every: 5000
  keep: 3
val:
  every: 10000
  max_samples: 0
  datasets:
    - {name: eth3d, root: "${LAS2_DATA}/ETH3D", protocol: eth3d}
    - {name: kitti2015, root: "${LAS2_DATA}/KITTI2015", protocol: kitti2015}
