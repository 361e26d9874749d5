# configs/on_policy.yaml with image-sampler rows on the first two views of each stable pose
# (about twice the image-sampled rows; the first view's rows are the same as on_policy.yaml's).
on_policy:
  per_view: 20
  views_per_pose: 2
