# Dex-Net 2.0's setup: an ABB YuMi-like parallel-jaw gripper with a 5 cm opening and a Primesense
# Carmine 1.08 depth camera 0.65-0.75 m above the table, looking 9-18 degrees off vertical. These
# are the defaults of every config, so a dataset made with this setup is byte for byte the one
# made without one. The values are written out so that this file reads as a template.
name: dexnet2
gripper:
  max_width: 0.05                  # opening, m
  jaw_size: [0.005, 0.02, 0.03]    # each jaw: thickness (closing axis), width, length (approach)
  tip_depth: 0.005                 # jaw tips beyond the grasp centre along the approach, m
  palm_size: [0.07, 0.03, 0.02]    # the palm box behind the jaws
finger_radius: 0.01                # soft contact patch radius, m (torsion 2/3 mu r)
camera:
  intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
  radius: [0.65, 0.75]                                  # camera distance to the table origin, m
  polar: [0.15707963267948966, 0.3141592653589793]      # 0.05 pi to 0.1 pi from vertical
  azimuth: [0.0, 6.283185307179586]
  sensor:                          # structured light, Kinect v1 / Primesense constants
    baseline: 0.075
    disparity_steps_per_px: 8
