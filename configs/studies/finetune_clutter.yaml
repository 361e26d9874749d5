# The default model fine-tuned on heap rows (configs/studies/clutter_rows.yaml) as make train
# fine-tunes it on single-object candidates: all rows are the image sampler's, a lower learning
# rate, a few epochs (docs/studies/clutter-training.md):
#   gqcnn train configs/studies/finetune_clutter.yaml \
#     --dataset data/studies/datasets/clutter_rows --out data/studies/models/clutter_ft
init_from: data/models/default
grasp_source: 1
epochs: 3
base_lr: 0.003
threads: 2
relative_crops: true  # as the default model (a mismatch is refused)
