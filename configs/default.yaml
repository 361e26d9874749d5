# The default dataset (`make dataset`): Dex-Net 2.0's settings, which are the defaults of
# dexgen.pipeline.DatasetConfig and the configs it nests (state, labels, projection).
# A config file holds only what it overrides; every missing key takes its default. Examples:
#   views_per_pose: 5
#   labels: {robust: {num_samples: 25}, threshold: 0.002}
# `dexgen generate` writes the resolved config into the dataset's manifest.json.
{}
