# Heap rows for training (docs/studies/clutter-training.md): piles of 5 of the first 200
# training objects (their CoACD decompositions ~25 min on 2 cores the first time), 300 scenes,
# 2 views each, the image sampler's candidates labelled analytically on the heap:
#   dexgen generate configs/studies/clutter_rows.yaml --out data/studies/datasets/clutter_rows \
#     --workers 2
meshes_dir: data/meshes/train
max_objects: 200
scene:
  scenes: 300
  views_per_scene: 2
  candidates: 100
  heap:
    kind: pile
    objects: 5
# The crops as the default dataset cuts them (configs/default.yaml), so a model trained there
# can be fine-tuned here.
projection: {crop_size: 64}
