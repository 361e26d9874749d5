# `make train`: what differs from gqcnn.train.TrainConfig's defaults (Dex-Net 2.0's recipe).
# The label threshold is the dataset's own (its manifest's config.labels.threshold).
epochs: 8
threads: 2
