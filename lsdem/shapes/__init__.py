"""Level-set shapes and particle libraries: signed-distance grids, surface nodes, mass properties,
descriptors, poses, the library and its HDF5 file, and the packed form the kernels read."""
