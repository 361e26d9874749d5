# A small, fast dataset (tests and smoke runs): what differs from configs/default.yaml.
meshes_dir: data/meshes/smoke
views_per_pose: 2
max_stable_poses: 3
shard_size: 500
labels:
  antipodal:
    num_grasps: 40
  robust:
    num_samples: 10
