"""Trajectories: pose math, pose integration, file formats."""
