"""The history and labels phase: the voxel volume, the utility maps (the history
encoding), the look-ahead gains and OracleDepth2 labels, the samples and their file.
"""
