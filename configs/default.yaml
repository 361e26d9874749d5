# The default dataset (`make dataset`): Dex-Net 2.0's settings (the defaults of
# dexgen.dataset.unit.DatasetConfig and the configs it nests: state, labels, projection) plus rows on
# the planner's own grasps (dexgen/dataset/on_policy.py): on the first three views of each stable pose,
# 10 image-sampler candidates on the sensor-noised render, labelled on the mesh with the
# evaluation's ground truth. Three settings keep `make dataset` within 10 minutes on 2 cores:
# the sensor model only over the object's window (noise_window; every crop lies inside it),
# the sampler's pair list bounded to 20,000 pairs a view and its clearance search to 200
# (the planner's: 100,000 and 2,000; a bound keeps a random subset of the edge pixels, so
# every pair stays equally likely).
# The crops are cut 64 px wide (2.7 mm a pixel, an 85 mm window at 0.7 m) before the resize to
# 32 x 32, instead of Dex-Net's 96 px (the finer cut shows the contact, docs/studies/crops.md;
# with metric crops, `crop_window` in a setup, 64 is the intermediate resampling before the resize).
# A config file holds only what it overrides; every missing key takes its default. Examples:
#   views_per_pose: 5
#   labels: {robust: {num_samples: 25}, threshold: 0.002}
# `dexgen generate` writes the resolved config into the dataset's manifest.json.
on_policy:
  per_view: 10
  views_per_pose: 3
  noise_window: true
  sampler: {max_clearance_tests: 200, max_pairs: 20000}
projection: {crop_size: 64}
