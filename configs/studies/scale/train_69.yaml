# The scale study (docs/studies/scale.md): the `small` network with absolute crops
# (configs/train.yaml without relative_crops) on 69 of data/studies/datasets/scale's training
# objects.
#   gqcnn train configs/studies/scale/train_69.yaml --dataset data/studies/datasets/scale \
#     --out data/studies/models/scale_69
epochs: 8
threads: 2
train_objects: 69
