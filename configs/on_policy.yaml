# The default dataset plus datapoints on the planner's own grasps (dexgen/on_policy.py): on the
# first view of each stable pose, 20 image-sampler candidates on the sensor-noised render,
# labelled on the mesh with the evaluation's ground truth.
on_policy:
  per_view: 20
  views_per_pose: 1
