# The GQ-CNN with angular bins (gqcnn.dense; docs/dense.md), the dense planner's network, on the
# default dataset's rows with their crops cut as the image lies:
#   dexgen recrop data/datasets/default data/datasets/default_unturned --no-rotate --workers 2
#   gqcnn train configs/train_angular.yaml --dataset data/datasets/default_unturned \
#     --out data/models/angular_default_pretrained
# (make dense; configs/finetune_angular.yaml follows)
kind: angular
variant: small
bins: 16
epochs: 8
batch_size: 128
lr: 0.001
threads: 2
