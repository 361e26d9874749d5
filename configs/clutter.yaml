# A clutter dataset: heaps of the training objects instead of single objects
# (dexgen.dataset.scenes). Each scene is a pile of 5 objects settled in MuJoCo; each view's
# image-sampler candidates on the whole heap become rows, labelled on the object their jaws
# close on, with collisions against every other object and the table. Add
# `scene: {physics: {}}` for the physical trial of every row in the heap itself.
meshes_dir: data/meshes/train
shard_size: 10000
scene:
  scenes: 2000
  views_per_scene: 2
  candidates: 100
  heap:
    kind: pile
    objects: 5
# The crops as the default dataset cuts them (configs/default.yaml), so a model trained there
# can be fine-tuned here.
projection: {crop_size: 64}
