"""Antipodal grasp candidates in a depth image (Dex-Net 2.0's image-based sampler), by topic:

* :mod:`.depth_image` — depth-image checks and inpainting;
* :mod:`.edges` — depth edges and antipodal pixel pairs;
* :mod:`.clearance` — the jaw clearance on the gripper's box layout;
* :mod:`.candidates` — the candidate record;
* :mod:`.sampling` — the sampler itself (``SamplerConfig``, ``sample_antipodal_image``).

It lives in dexgen because both the planner (``gqcnn.policy``) and the dataset generator (for
datapoints on the grasps the planner proposes) use it.
"""
