# The shipped default LAS2-S, stage 2: self-distillation on the stage-1 data. The teacher is the frozen stage-1
# model fed the clean crop; the student gets a strong photometric perturbation of it (PhotometricConfig
# defaults); loss = smooth-L1 to the ground truth + (1 − cosine) feature alignment over the four levels.
#   LAS2_DATA=../shared/data las2 train las2:default-s-stage2 --out runs/default-s-stage2
base: default-s-stage1.yaml
stage: 2
steps: 150
model:
  weights: runs/default-s-stage1/last.safetensors
optim:
  lr: 2.0e-4
data:
  train:
    - {name: synthetic, num_samples: 4000, height: 288, width: 576, seed: 1}
    - {name: sceneflow, root: "${LAS2_DATA}/SceneFlow", repeat: 40}
  perturb: {}
teacher:
  mode: fixed
loss:
  disparity_weight: 1.0
  feature_weight: 1.0
