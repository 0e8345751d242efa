"""The exploration and on-policy rounds phase: the exploration room, the strategies, the
simulator, its statistics and report, the on-policy rounds, classification beside
exploration.
"""
