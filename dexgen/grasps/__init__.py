"""Grasps and their labels: the gripper, antipodal sampling, collisions, robust epsilon, crops."""
