"""Whole-body control: stage-agnostic PlaCo controller (targets, contacts, walking) for the simulator."""

from locoman.wbc.controller import TickResult, WholeBodyController, pose, rpy_matrix
from locoman.wbc.walking import DcmStabiliser, WalkParameters

__all__ = ["DcmStabiliser", "TickResult", "WalkParameters", "WholeBodyController", "pose", "rpy_matrix"]
