# The scale study's 261 k-row model of both object families (scale_277) fine-tuned on the
# planner's own candidates, the image-sampled rows of configs/studies/on_policy_x2.yaml's dataset
# (docs/studies/scale.md):
#   gqcnn train configs/studies/scale/finetune_277.yaml \
#     --dataset data/studies/datasets/on_policy_x2 --out data/studies/models/scale_277_ft
init_from: data/studies/models/scale_277
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
