# The angular GQ-CNN (configs/train_angular.yaml) fine-tuned on the image sampler's own
# candidates (the rows made on the planner's views), as configs/finetune.yaml does for the CEM's:
#   gqcnn train configs/finetune_angular.yaml --dataset data/datasets/default_unturned \
#     --init-from data/models/angular_default_pretrained --out data/models/angular_default
kind: angular
variant: small
bins: 16
epochs: 3
batch_size: 128
lr: 0.0003
grasp_source: 1
threads: 2
