# The next objects with physical labels (README "Session 16"): configs/physics_mixed.yaml on the
# next 160 procedural and the next 160 pybullet_data training objects (those physics_mixed did not
# take), to join with it by `dexgen concat`:
#   dexgen meshes merge data/meshes/mixed_b data/meshes/train data/meshes/pybullet/train \
#     --skip 240 --first 160
#   dexgen generate configs/physics_mixed_b.yaml --out data/datasets/physics_mixed_b --workers 2
#   dexgen meshes merge data/meshes/mixed400 data/meshes/train data/meshes/pybullet/train --first 400
#   dexgen concat data/datasets/physics_mixed400 data/datasets/physics_mixed \
#     data/datasets/physics_mixed_b --meshes data/meshes/mixed400
meshes_dir: data/meshes/mixed_b
max_objects: 320
max_stable_poses: 5
views_per_pose: 1
on_policy:
  per_view: 40
  views_per_pose: 1
  noise_window: true
  physics: {}
  physics_draws: 3  # soft labels (Session 20); sessions 15-16 ran 1 draw, ~2.5x faster
projection: {crop_size: 64}  # as make dataset (README "Session 20"); 96 remakes the tables of sessions 13-17
