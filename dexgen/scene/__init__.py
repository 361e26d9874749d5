"""The scene and the sensor: camera, state sampler, Embree depth rendering, sensor and
image noise."""
