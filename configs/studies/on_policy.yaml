# Dex-Net 2.0's settings plus datapoints on the planner's own grasps (dexgen/dataset/on_policy.py):
# on the first view of each stable pose, 20 image-sampler candidates on the sensor-noised render,
# labelled on the mesh with the evaluation's ground truth, with the full clearance search
# (configs/default.yaml, the default dataset, has 10 candidates on three views and a search of
# 200 pairs; docs/studies/on-policy-data.md).
#   dexgen generate configs/studies/on_policy.yaml --out data/studies/datasets/on_policy --workers 2
on_policy:
  per_view: 20
  views_per_pose: 1
