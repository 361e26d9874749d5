# Fine-tune the default model (`make train`) on physical labels: the image-sampled rows of a
# dataset made with on_policy.physics (configs/physics_labels.yaml), each row's target its MuJoCo
# outcome instead of the analytic label; rows whose pose tipped in MuJoCo are left out. The target
# is the share of the row's executions that held (soft_labels; the dataset's
# on_policy.physics_draws > 1); validation is on the first execution's outcome
# (physics_success). For a dataset of one draw set soft_labels: false. What the fine-tuning
# changes, against MuJoCo and the analytic ground truth: docs/studies/physical-labels.md.
#   gqcnn train configs/finetune_physics.yaml --dataset data/datasets/physics \
#     --out data/models/physics
init_from: data/models/default
grasp_source: 1
label: physics
epochs: 8
base_lr: 0.003
threads: 2
relative_crops: true  # as the default model (a mismatch is refused)
soft_labels: true  # the share held over the physics_draws executions
