# Physical labels on procedural and pybullet_data objects (README "Session 15"): as
# configs/physics_labels.yaml, on a mesh folder of the first 240 procedural and the first 240
# pybullet_data training objects:
#   dexgen meshes import-pybullet data/meshes/pybullet
#   dexgen meshes merge data/meshes/mixed data/meshes/train data/meshes/pybullet/train --first 240
#   dexgen generate configs/physics_mixed.yaml --out data/datasets/physics_mixed --workers 2
#   gqcnn train configs/finetune_physics.yaml --dataset data/datasets/physics_mixed \
#     --out data/models/physics_mixed
meshes_dir: data/meshes/mixed
max_objects: 480
max_stable_poses: 5
views_per_pose: 1
on_policy:
  per_view: 40
  views_per_pose: 1
  noise_window: true
  physics: {}
  physics_draws: 3  # soft labels (Session 20); sessions 15-16 ran 1 draw, ~2.5x faster
projection: {crop_size: 64}  # as make dataset (README "Session 20"); 96 remakes the tables of sessions 13-17
