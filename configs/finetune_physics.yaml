# Fine-tune the default model (`make train`) on physical labels: the image-sampled rows of a
# dataset made with on_policy.physics (configs/physics_labels.yaml), each row's target its MuJoCo
# outcome (physics_success) instead of the analytic label; rows whose pose tipped in MuJoCo are
# left out. README "Session 14" gives what it changes, against MuJoCo and the analytic ground truth.
#   gqcnn train configs/finetune_physics.yaml --dataset data/datasets/physics \
#     --out data/models/physics
init_from: data/models/default
grasp_source: 1
label: physics
epochs: 8
base_lr: 0.003
threads: 2
relative_crops: true  # as the default model (a mismatch is refused)
