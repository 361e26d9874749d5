# The scale study's largest dataset (README "Scale"): the default recipe on the procedural
# training objects and pybullet_data's training objects together, 12 views per stable pose.
#   dexgen meshes merge data/meshes/scale data/meshes/train data/meshes/pybullet/train
#   dexgen generate configs/scale.yaml --out data/datasets/scale --workers 2
# Smaller sizes train on nested subsets of its training objects (`train_objects` of the
# training config), validated on the same held-out objects.
meshes_dir: data/meshes/scale
views_per_pose: 12
