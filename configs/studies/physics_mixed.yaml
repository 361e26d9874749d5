# Physical labels on procedural and pybullet_data objects (docs/studies/physical-labels.md): as
# configs/physics_labels.yaml, on a mesh folder of the first 240 procedural and the first 240
# pybullet_data training objects:
#   dexgen meshes import-pybullet data/meshes/pybullet
#   dexgen meshes merge data/meshes/mixed data/meshes/train data/meshes/pybullet/train --first 240
#   dexgen generate configs/studies/physics_mixed.yaml --out data/studies/datasets/physics_mixed \
#     --workers 2
#   gqcnn train configs/finetune_physics.yaml --dataset data/studies/datasets/physics_mixed \
#     --out data/studies/models/physics_mixed
meshes_dir: data/meshes/mixed
max_objects: 480
max_stable_poses: 5
views_per_pose: 1
on_policy:
  per_view: 40
  views_per_pose: 1
  noise_window: true
  physics: {}
  physics_draws: 3  # the soft labels of configs/finetune_physics.yaml; 1 draw is ~2.5x faster
projection: {crop_size: 64}  # as make dataset (96: Dex-Net's cut, docs/studies/crops.md)
