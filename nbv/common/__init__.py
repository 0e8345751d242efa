"""What every phase shares: the camera, the tables of names, atomic writes and the one
HDF5 helper, the way work is spread, the design settings, and params.yaml as dataclasses.
"""
