# configs/studies/on_policy.yaml with image-sampler rows on the first two views of each stable pose
# (about twice the image-sampled rows; the first view's rows are the same as on_policy.yaml's;
# docs/studies/on-policy-data.md).
#   dexgen generate configs/studies/on_policy_x2.yaml --out data/studies/datasets/on_policy_x2 \
#     --workers 2
on_policy:
  per_view: 20
  views_per_pose: 2
