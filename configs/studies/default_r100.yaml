# configs/default.yaml with every label (both grasp sources) estimated from 100 robust samples
# instead of 25: the same rows, grasps and crops, only relabelled (a fresh 25-sample label
# differs from the stored one on 12.6 % of the validation rows, a 100-sample one on 6.3 %;
# docs/studies/label-noise-and-the-ruler.md). The rest is the default recipe.
#   dexgen generate configs/studies/default_r100.yaml --setup dexnet2 \
#     --out data/studies/datasets/r100 --workers 2
on_policy:
  per_view: 10
  views_per_pose: 3
  noise_window: true
  sampler: {max_clearance_tests: 200, max_pairs: 20000}
projection: {crop_size: 64}
labels: {robust: {num_samples: 100}}
