# configs/studies/on_policy.yaml with the mesh-sampled crops cut from the sensor-noised, inpainted
# view (dexgen/scene/sensor.py) instead of the clean render: every training crop looks like a
# camera's (docs/studies/on-policy-data.md).
on_policy:
  per_view: 20
  views_per_pose: 1
view_noise:
  kind: sensor
