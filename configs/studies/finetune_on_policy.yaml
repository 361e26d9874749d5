# Fine-tune a trained model on the planner's own candidates only: the image-sampled rows
# (grasp_source 1) of a dataset made with on_policy rows (configs/on_policy.yaml), starting from
# the model trained on the mixed dataset, at a lower learning rate, for a few epochs.
#   gqcnn train configs/finetune_on_policy.yaml --dataset data/datasets/on_policy \
#     --out data/models/on_policy_ft
init_from: data/models/on_policy
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
