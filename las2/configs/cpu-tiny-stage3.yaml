# Stage 3 (pseudo-labels, clamped loss τ = 10 px) with TinyStereoNet on a folder of pairs, e.g.
#   las2 pseudo-label PAIRS --teacher runs/tiny1/last.pt --out LABELS
#   las2 train las2:cpu-tiny-stage3 data.train.0.root=PAIRS data.train.0.labels=LABELS --out runs/tiny3
base: cpu-tiny-stage1.yaml
stage: 3
steps: 100
optim:
  lr: 5.0e-4
loss:
  clamp: 10.0
data:
  crop: [64, 128]
  train:
    - {name: pseudo, pairs: folder, root: "${LAS2_DATA}/unlabeled", labels: "${LAS2_DATA}/pseudo"}
