# The scale study (docs/studies/scale.md): the `small` network with absolute crops
# (configs/train.yaml without relative_crops) on all 1106 of data/studies/datasets/scale's
# training objects (1,044,470 rows), 4 epochs (4.2 M samples, twice the 277-object run's 8 epochs).
#   gqcnn train configs/studies/scale/train_1106.yaml --dataset data/studies/datasets/scale \
#     --out data/studies/models/scale_1106
epochs: 4
threads: 2
train_objects: 1106
