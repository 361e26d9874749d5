# Heaps for the volumetric network beside the GQ-CNN (docs/volumetric.md): piles of 5 training
# objects, each view fused into the workspace's TSDF volume (40^3 voxels over 0.30 m), and
# every grasp executed in the heap in MuJoCo: the image sampler's candidates on each view (the
# GQ-CNN's rows, with their crops) and grasps drawn on the surface of the scene's fused volume
# (the volumetric network's own, without a crop). Both networks train on these trials.
#   dexgen generate configs/clutter_volume.yaml --out data/datasets/clutter_volume --workers 2
#   gqcnn train configs/volume_train.yaml --dataset data/datasets/clutter_volume \
#     --out data/models/volumetric
meshes_dir: data/meshes/train
shard_size: 10000
scene:
  scenes: 400
  views_per_scene: 2
  candidates: 40
  heap:
    kind: pile
    objects: 5
  physics: {}
  volume:
    grasps: 40
    sampler: {orientation: top_down}
# The crops as the default dataset cuts them (configs/default.yaml), so a model trained there
# can be fine-tuned here.
projection: {crop_size: 64}
