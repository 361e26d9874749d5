# The scale study (README "Scale"): configs/train.yaml on all 1106 of data/datasets/scale's
# training objects (1,044,470 rows), 4 epochs (4.2 M samples, twice the 277-object run's 8 epochs).
epochs: 4
threads: 2
train_objects: 1106
