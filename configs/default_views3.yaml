# The default dataset (configs/default.yaml) with the planner's candidates on the first three
# views of each stable pose instead of one: 361,864 rows (about 3x the 44,012 image-sampled
# ones), ~700 s on 2 cores instead of 354 s (over `make dataset`'s 10-minute budget). Trained with
# `make train`'s two configs, it ranks the planner's candidates better on pybullet_data's
# held-out objects (within-image AUC 0.802 -> 0.832, CEM 65.5 -> 70.5 %; session 10, README).
#   .venv/bin/dexgen generate configs/default_views3.yaml --out data/datasets/default_views3 --workers 2
on_policy:
  per_view: 10
  views_per_pose: 3
  sampler: {max_clearance_tests: 200}
