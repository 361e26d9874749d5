# The scale study (docs/studies/scale.md): the `small` network with absolute crops
# (configs/train.yaml without relative_crops) on 277 of data/studies/datasets/scale's training
# objects.
#   gqcnn train configs/studies/scale/train_277.yaml --dataset data/studies/datasets/scale \
#     --out data/studies/models/scale_277
epochs: 8
threads: 2
train_objects: 277
