# The scale study (README "Scale"): configs/train.yaml on all 1106 of data/datasets/scale's
# training objects (1,044,470 rows), 4 epochs: about 25 min on 2 cores, inside make train's 30 min budget.
epochs: 4
threads: 2
train_objects: 1106
