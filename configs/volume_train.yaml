# The volumetric network (gqcnn.volume_net, VGN's layout for a CPU) on a clutter dataset with
# volumes (configs/clutter_volume.yaml): one view's volume a sample, random quarter turns,
# Adam (docs/volumetric.md).
#   gqcnn train configs/volume_train.yaml --dataset data/datasets/clutter_volume \
#     --out data/models/volumetric
kind: volumetric
epochs: 20
batch_scenes: 8
lr: 0.001
views: "1"
augment: true
threads: 2
