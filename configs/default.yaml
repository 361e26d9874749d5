# The default dataset (`make dataset`): Dex-Net 2.0's settings (the defaults of
# dexgen.pipeline.DatasetConfig and the configs it nests: state, labels, projection) plus rows on
# the planner's own grasps (dexgen/on_policy.py): on the first view of each stable pose, 10
# image-sampler candidates on the sensor-noised render, labelled on the mesh with the
# evaluation's ground truth; the sampler's clearance search is bounded to 200 pairs a view
# (2,000 in the planner), which keeps `make dataset` within 10 minutes on 2 cores.
# A config file holds only what it overrides; every missing key takes its default. Examples:
#   views_per_pose: 5
#   labels: {robust: {num_samples: 25}, threshold: 0.002}
# `dexgen generate` writes the resolved config into the dataset's manifest.json.
on_policy:
  per_view: 10
  sampler: {max_clearance_tests: 200}
