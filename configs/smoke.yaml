# A small, fast dataset (tests and smoke runs): what differs from configs/default.yaml.
meshes_dir: data/meshes/train  # made by `make dataset` (or `dexgen meshes generate data/meshes/train -n 600 -s 0`)
views_per_pose: 2
max_stable_poses: 3
shard_size: 500
labels:
  antipodal:
    num_grasps: 40
  robust:
    num_samples: 10
