# A Robotiq 2F-85-like parallel gripper and an Intel RealSense D435-like depth camera 0.4-0.6 m
# above the table.
# Gripper: the 85 mm stroke and 22 mm wide finger pads of Robotiq's 2F-85 data sheet; the pad
# thickness, finger length and the palm box are approximate (boxes around the fingers' links and
# the body), enough for collision checks and the planner's clearance, not a CAD model.
# Camera: the D435's published depth field of view, 87 x 58 degrees, at its 848 x 480 depth mode
# (fx = 424 / tan(43.5 deg), fy = 240 / tan(29 deg)); active stereo with a 50 mm baseline, so the
# sensor model's baseline is 0.05 m; its other noise constants stay the structured-light ones.
name: robotiq_d435
gripper:
  max_width: 0.085
  jaw_size: [0.008, 0.022, 0.04]
  tip_depth: 0.008
  palm_size: [0.15, 0.06, 0.04]
finger_radius: 0.011
camera:
  intrinsics: {fx: 446.80277311912806, fy: 432.97146126514167, cx: 423.5, cy: 239.5,
               width: 848, height: 480}
  radius: [0.4, 0.6]
  polar: [0.15707963267948966, 0.3141592653589793]
  azimuth: [0.0, 6.283185307179586]
  sensor:
    baseline: 0.05
# Metric crops: each crop covers 2 x the opening at the grasp's depth, whatever the camera
# distance. (2.56 x, 0.2176 m, as Dex-Net's 96 px at 0.7 m through fx = 525 cover its 5 cm opening,
# needs a border margin of up to 172 px in the 480-row image and drops the grasps of objects near
# its edges: in two measurements 0.17 m took the CEM from 55.5 to 64.0 % and from 56.0 to 61.0 %,
# "no grasp" from 18 to 13 %; docs/setups.md.)
crop_window: 0.17
