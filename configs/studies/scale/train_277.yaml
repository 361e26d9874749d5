# The scale study (README "Scale"): configs/train.yaml on 277 of data/datasets/scale's training objects.
epochs: 8
threads: 2
train_objects: 277
