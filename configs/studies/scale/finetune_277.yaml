# Issue 13 lever: the 261 k-row mixed model (scale_277) fine-tuned on the planner's own candidates,
# as configs/finetune_on_policy.yaml does for data/models/on_policy:
#   gqcnn train configs/scale/finetune_277.yaml --dataset data/datasets/on_policy_x2 \
#     --out data/models/scale_277_ft
init_from: data/models/scale_277
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
