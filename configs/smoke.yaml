# A small, fast dataset (tests and smoke runs): what differs from the defaults (Dex-Net 2.0's
# settings, without the on-policy rows of configs/default.yaml). Its meshes are the default
# data/meshes/train, which `make dataset` makes.
views_per_pose: 2
max_stable_poses: 3
shard_size: 500
labels:
  antipodal:
    num_grasps: 40
  robust:
    num_samples: 10
