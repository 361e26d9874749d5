meshes_dir: data/meshes/train
seed: 0
views_per_pose: 5
max_stable_poses: 10
max_objects: null
shard_size: 10000
validation_fraction: 0.2
noisy_images: false
store_views: false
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
labels:
  gripper:
    max_width: 0.05
    jaw_size:
    - 0.005
    - 0.02
    - 0.03
    tip_depth: 0.005
    palm_size:
    - 0.07
    - 0.03
    - 0.02
    mesh_file: null
    mesh_pose:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 1.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 1.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 1.0
  antipodal:
    num_grasps: 100
    sampling_friction: 0.6
    min_contact_dist: 0.0025
    surface_points: 500
    directions_per_point: 2
    max_rounds: 8
    dedup_dist: 0.0025
    dedup_alpha: 0.005
  robust:
    num_samples: 25
    friction_sigma: 0.1
    grasp_trans_sigma: 0.005
    grasp_rot_sigma: 0.001
    obj_trans_sigma: 0.01
    obj_rot_sigma: 0.01
    num_cone_faces: 8
    finger_radius: 0.01
    torque_scaling: 10.0
  collision:
    parallel_tolerance_deg: 5.0
    approach_angles_deg:
    - 0.0
    - -5.0
    - 5.0
    - -10.0
    - 10.0
    approach_dist: 0.1
    approach_step: 0.005
  friction: 0.5
  threshold: 0.002
projection:
  crop_size: 96
  out_size: 32
  max_axis_tilt_deg: 30.0
