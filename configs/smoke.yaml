# A small, fast dataset (tests and smoke runs): what differs from configs/default.yaml.
# Its meshes are the default data/meshes/train, which `make dataset` makes.
views_per_pose: 2
max_stable_poses: 3
shard_size: 500
labels:
  antipodal:
    num_grasps: 40
  robust:
    num_samples: 10
