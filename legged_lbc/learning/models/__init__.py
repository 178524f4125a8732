"""Policy models resolved by rsl_rl through `class_name`."""

from legged_lbc.learning.models.teacher import TeacherModel

__all__ = ["TeacherModel"]
