"""The dataset: work units, on-policy rows, the sharded HDF5 format, the generation run
and its tools."""
