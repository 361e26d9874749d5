# `make train`, second stage: the model pretrained on all rows of the default dataset
# (configs/train.yaml -> data/models/default_pretrained), fine-tuned on the planner's own
# candidates only (the image-sampled rows, grasp_source 1) at a lower learning rate for a few
# epochs (`make train SETUP=...` passes --init-from for another setup's folders).
init_from: data/models/default_pretrained
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
relative_crops: true  # as the pretrained model (a mismatch is refused)
