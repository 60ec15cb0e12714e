"""Trajectory evaluation: association, alignment, ATE, RPE, the KITTI odometry metric, plots.

Metric modules are pure (arrays in, dataclasses out); `report` ties them together for files.
"""

from dashvo.evaluation.report import evaluate_against_reference, evaluate_trajectories

__all__ = ["evaluate_against_reference", "evaluate_trajectories"]
