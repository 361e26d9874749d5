# More objects with physical labels (docs/studies/physical-labels.md):
# configs/studies/physics_mixed.yaml on the next 160 procedural and the next 160 pybullet_data
# training objects (those physics_mixed does not take), to join with it by `dexgen concat`:
#   dexgen meshes merge data/meshes/mixed_b data/meshes/train data/meshes/pybullet/train \
#     --skip 240 --first 160
#   dexgen generate configs/studies/physics_mixed_b.yaml \
#     --out data/studies/datasets/physics_mixed_b --workers 2
#   dexgen meshes merge data/studies/meshes/mixed400 data/meshes/train \
#     data/meshes/pybullet/train --first 400
#   dexgen concat data/studies/datasets/physics_mixed400 data/studies/datasets/physics_mixed \
#     data/studies/datasets/physics_mixed_b --meshes data/studies/meshes/mixed400
meshes_dir: data/meshes/mixed_b
max_objects: 320
max_stable_poses: 5
views_per_pose: 1
on_policy:
  per_view: 40
  views_per_pose: 1
  noise_window: true
  physics: {}
  physics_draws: 3  # the soft labels of configs/finetune_physics.yaml; 1 draw is ~2.5x faster
projection: {crop_size: 64}  # as make dataset (96: Dex-Net's cut, docs/studies/crops.md)
