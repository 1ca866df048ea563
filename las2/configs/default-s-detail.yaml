# Continue the shipped LAS2-S for full-resolution detail (one command on a fresh checkout):
#   LAS2_DATA=../shared/data las2 train las2:default-s-detail --out runs/default-s-detail
# Against las2:default-s-continue: 320×640 crops at batch 2 (the detail that is missing lives at full
# resolution), SGBM labels without the edge mask (label_policy edge: none; SGBM does not blur depth edges and
# the left-right check catches most of its boundary errors, so the edge mask would remove most of the boundary
# labels), and the two losses for the pixels a label leaves out, at small weights beside the pseudo-label loss:
# edge-aware smoothness and photometric reconstruction (las2.train.unlabeled_losses). The procedural scenes are
# rendered at 384×768 to fit the larger crops. The labels are written into runs/pseudo/sgbm-unlabeled-noedge on
# first use. Change `seed` for every new run.
base: default-s-continue.yaml
seed: 8
steps: 4000
batch:
  total: 2
  per_device: 2
optim:
  lr: 1.0e-4
data:
  crop: [320, 640]
  train:
    - {name: pseudo, pairs: folder, root: "${LAS2_DATA}/unlabeled", labels: runs/pseudo/sgbm-unlabeled-noedge, teacher: sgbm, label_policy: {edge: none}, cache: true, repeat: 120}
    - {name: synthetic, num_samples: 3800, height: 384, width: 768, seed: 18}
loss:
  smoothness: 2.0
  photometric: 2.0
