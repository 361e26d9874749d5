# A short training run (tests and smoke runs): what differs from TrainConfig's defaults.
epochs: 3
batch_size: 32
threads: 2
max_train_samples_per_epoch: 3000
