meshes_dir: data/meshes/train
state:
  friction_mean: 0.5
  friction_std: 0.1
  friction_min: 0.0
  friction_max: 1.0
  pose_by_probability: false
  planar_translation: 0.1
  camera_radius:
  - 0.65
  - 0.75
  camera_azimuth:
  - 0.0
  - 6.283185307179586
  camera_polar:
  - 0.15707963267948966
  - 0.3141592653589793
  intrinsics:
    fx: 525.0
    fy: 525.0
    cx: 319.5
    cy: 239.5
    width: 640
    height: 480
