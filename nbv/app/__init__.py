"""The user's front: the ``nbv`` command, the shard inspector, pictures, and the design
ablations queued as DVC experiments.
"""
