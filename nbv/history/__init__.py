"""Phase 2, history and labels: the voxel volume, the utility maps (the history
encoding), the look-ahead gains and OracleDepth2 labels, the samples and their file.
"""
