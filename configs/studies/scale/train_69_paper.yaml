# The scale study's network axis (docs/studies/scale.md): configs/studies/scale/train_69.yaml
# with the `paper` network instead of `small` (69 training objects, 66,259 rows, 8 epochs).
variant: paper
epochs: 8
threads: 2
train_objects: 69
