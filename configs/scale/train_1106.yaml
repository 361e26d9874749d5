# The scale study (README "Scale"): configs/train.yaml on all 1106 of data/datasets/scale's
# training objects (1,044,470 rows).
epochs: 8
threads: 2
train_objects: 1106
