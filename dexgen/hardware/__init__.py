"""The hardware a setup names: the parallel-jaw gripper (geometry and python-fcl colliders)
and the camera's pinhole intrinsics."""
