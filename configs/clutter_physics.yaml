# Heap rows with physical labels, the route to a model for heaps (docs/studies/clutter.md):
# piles of 5 of the first 200 training objects, 120 scenes, 2 views each, the image sampler's
# 100 candidates a view, every row executed in the heap itself in MuJoCo (23,493 rows, about
# 0.2 CPU-s a row: 47 min on 2 workers once the objects' decompositions are cached):
#   dexgen generate configs/clutter_physics.yaml --out data/datasets/clutter_physics --workers 2
#   gqcnn train configs/finetune_clutter_physics.yaml --dataset data/datasets/clutter_physics \
#     --out data/models/clutter_physics
meshes_dir: data/meshes/train
max_objects: 200
scene:
  scenes: 120
  views_per_scene: 2
  candidates: 100
  heap:
    kind: pile
    objects: 5
  physics: {}
# The crops as the default dataset cuts them (configs/default.yaml), so a model trained there
# can be fine-tuned here.
projection: {crop_size: 64}
