# Issue 13 lever: the 1 M-row model (scale_1106) fine-tuned on the planner's own candidates,
# as configs/finetune_on_policy.yaml does for data/models/on_policy:
#   gqcnn train configs/scale/finetune_1106.yaml --dataset data/datasets/on_policy_x2 \
#     --out data/models/scale_1106_ft
init_from: data/models/scale_1106
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
