# `make train`: what differs from gqcnn.train.TrainConfig's defaults (Dex-Net 2.0's recipe).
# The label threshold is the dataset's own (its manifest's config.labels.threshold).
# relative_crops: the network sees each crop minus its grasp depth (the surface relative to the
# jaws) instead of absolute depths (object-wise validation 83.9 -> 85.7 %, the within-image AUC of
# the planner's candidates 0.823 -> 0.836 and 0.767 -> 0.802 on pybullet_data;
# docs/studies/networks-and-fine-tuning.md).
epochs: 8
threads: 2
relative_crops: true
