# Stage 1: supervised training on the union of the seven synthetic datasets, 200K steps.
# Loss: smooth-L1 on the full-resolution disparity over pixels with 0 < gt < 192 (LAS2-H: sequence loss).
base: _recipe.yaml
stage: 1
steps: 200000
data:
  train:
    - {name: sceneflow, root: "${LAS2_DATA}/SceneFlow"}
    - {name: fallingthings, root: "${LAS2_DATA}/FallingThings"}
    - {name: fsd, root: "${LAS2_DATA}/FSD"}
    - {name: crestereo, root: "${LAS2_DATA}/CREStereo"}
    - {name: vkitti2, root: "${LAS2_DATA}/VKITTI2"}
    - {name: tartanair, root: "${LAS2_DATA}/TartanAir"}
    - {name: dynamic-replica, root: "${LAS2_DATA}/DynamicReplica"}
