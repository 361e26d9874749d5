# The default model fine-tuned on heap rows with physical labels (configs/clutter_physics.yaml):
# each row's target its strict MuJoCo outcome in the heap, the recipe of
# configs/finetune_physics.yaml with one execution a row (55 s; docs/studies/clutter.md):
#   gqcnn train configs/finetune_clutter_physics.yaml --dataset data/datasets/clutter_physics \
#     --out data/models/clutter_physics
init_from: data/models/default
grasp_source: 1
label: physics
epochs: 8
base_lr: 0.003
threads: 2
relative_crops: true  # as the default model (a mismatch is refused)
soft_labels: false
