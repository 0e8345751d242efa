"""The dataset and training phase: the neighbourhood dataset and the on-policy mix, the
shard format, the model inputs, the networks, checkpoints, training and evaluation.
"""
