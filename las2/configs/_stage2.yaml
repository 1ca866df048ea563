# Stage 2: self-distillation, 50K steps. The teacher is a frozen copy of the stage-1 weights fed the clean crop;
# the student gets a photometric perturbation of it (las2.data.augmentation.PhotometricConfig defaults; set
# data.perturb.<field>=... to change them). Loss = L_disp(student, gt) + 1 − mean cos(f_student, f_teacher)
# over the four feature levels of both views. teacher.mode: fixed (default) | ema | copy (the paper's ablation).
base: _stage1.yaml
stage: 2
steps: 50000
data:
  perturb: {}
teacher:
  mode: fixed
  weights: null       # null = the student's initial weights (model.weights)
  ema_decay: 0.999
  copy_every: 1000
loss:
  disparity_weight: 1.0
  feature_weight: 1.0
  feature_levels: null
