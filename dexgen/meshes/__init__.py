"""Mesh intake: reading, repairing, canonicalising and posing meshes; procedural and
pybullet_data objects."""
