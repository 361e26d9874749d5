# The scale study's dataset (docs/studies/scale.md): Dex-Net 2.0's recipe (no on-policy rows)
# on the procedural training objects and pybullet_data's training objects together, 12 views per
# stable pose.
#   dexgen meshes import-pybullet data/meshes/pybullet
#   dexgen meshes merge data/meshes/scale data/meshes/train data/meshes/pybullet/train
#   dexgen generate configs/studies/scale.yaml --out data/studies/datasets/scale --workers 2
# Smaller sizes train on nested subsets of its training objects (`train_objects` of the
# training configs configs/studies/scale/train_N.yaml), validated on the same held-out objects.
meshes_dir: data/meshes/scale
views_per_pose: 12
