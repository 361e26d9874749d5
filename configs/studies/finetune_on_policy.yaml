# Fine-tune a trained model on the planner's own candidates only: the image-sampled rows
# (grasp_source 1) of a dataset made with on_policy rows (configs/studies/on_policy.yaml),
# starting from the model configs/train.yaml trained on all its rows, at a lower learning rate,
# for a few epochs (docs/studies/on-policy-data.md):
#   gqcnn train configs/train.yaml --dataset data/studies/datasets/on_policy \
#     --out data/studies/models/on_policy
#   gqcnn train configs/studies/finetune_on_policy.yaml --dataset data/studies/datasets/on_policy \
#     --out data/studies/models/on_policy_ft
init_from: data/studies/models/on_policy
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
relative_crops: true  # as configs/train.yaml, which trains the starting model (a mismatch is refused)
