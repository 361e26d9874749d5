# Physical labels (docs/physics.md): the planner's own candidates on 120 training objects, each
# executed in MuJoCo in its state (dexgen/dataset/on_policy.py, extra [physics]) and stored beside
# its analytic label (physics_success, physics_settle_deg). On the first view of each of the
# first five stable poses, 40 image-sampler candidates with the planner's sampler settings on
# the sensor-noised render (noise over the object's window only), each executed three times: at
# the view's friction and at two frictions drawn again (physics_draws; the share held is the
# soft label that configs/finetune_physics.yaml trains on; 49 min on 2 workers, against about
# 20 min for one draw). About 0.12 CPU-s a trial; CoACD decompositions are cached in
# data/meshes/train/.physics. Fine-tune on these rows with configs/finetune_physics.yaml:
#   dexgen generate configs/physics_labels.yaml --out data/datasets/physics --workers 2
#   gqcnn train configs/finetune_physics.yaml --dataset data/datasets/physics \
#     --out data/models/physics
max_objects: 120
max_stable_poses: 5
views_per_pose: 1
on_policy:
  per_view: 40
  views_per_pose: 1
  noise_window: true
  physics: {}
  physics_draws: 3
projection: {crop_size: 64}  # as make dataset (96: Dex-Net's cut, docs/studies/crops.md)
