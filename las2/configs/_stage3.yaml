# Stage 3: real images with teacher pseudo-labels (run `las2 pseudo-label` first), 200K steps.
# Loss: Σ M·min(ℓ, τ) / Σ M with τ = 10 px, ℓ the per-pixel smooth-L1 and M the pseudo-label mask.
# Each entry reads the pairs with the `pairs` reader and the labels written by `las2 pseudo-label`.
base: _recipe.yaml
stage: 3
steps: 200000
loss:
  clamp: 10.0
data:
  train:
    - {name: pseudo, pairs: flickr1024, root: "${LAS2_DATA}/Flickr1024", labels: "${LAS2_DATA}/pseudo/Flickr1024"}
    - {name: pseudo, pairs: instereo2k, root: "${LAS2_DATA}/InStereo2K", labels: "${LAS2_DATA}/pseudo/InStereo2K"}
    - {name: pseudo, pairs: holopix50k, root: "${LAS2_DATA}/Holopix50K", labels: "${LAS2_DATA}/pseudo/Holopix50K"}
    - {name: pseudo, pairs: drivingstereo, root: "${LAS2_DATA}/DrivingStereo", labels: "${LAS2_DATA}/pseudo/DrivingStereo"}
    - {name: pseudo, pairs: southkensv, root: "${LAS2_DATA}/SouthKensington", labels: "${LAS2_DATA}/pseudo/SouthKensington"}
    - {name: pseudo, pairs: uasol, root: "${LAS2_DATA}/UASOL", labels: "${LAS2_DATA}/pseudo/UASOL"}
