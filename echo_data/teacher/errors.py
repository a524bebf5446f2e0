"""Errors in what the user asked of the teacher (weights, layers, device), each tied to the flag to change."""
from __future__ import annotations


class TeacherError(ValueError):
    """One line for the user; `flag` names the command-line option it is about (e.g. '--weights')."""

    def __init__(self, flag: str, message: str):
        self.flag = flag
        self.message = message
        super().__init__(message)
