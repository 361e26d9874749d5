# The scale study's 1 M-row model (scale_1106) fine-tuned on the planner's own candidates, the
# image-sampled rows of configs/studies/on_policy_x2.yaml's dataset (docs/studies/scale.md):
#   gqcnn train configs/studies/scale/finetune_1106.yaml \
#     --dataset data/studies/datasets/on_policy_x2 --out data/studies/models/scale_1106_ft
init_from: data/studies/models/scale_1106
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
