"""
The core's two errors: a malformed request, and a well-formed one that no plan makes safe.

``InvalidInput`` is the caller's to fix (exit status 2 offline); ``Infeasible`` is the
physics' verdict (exit status 1, a rejected request online).
"""

from typing import Optional


class InvalidInput(ValueError):
    """
    A request field is malformed: the message names the field and what is accepted.

    Parameters
    ----------
    field : str
        The field, dotted for nested ones (``ellipse.semi_axes``).
    problem : str
        What is wrong with the value given.
    accepted : str
        What the field accepts (with its unit), or empty.

    """

    def __init__(self, field: str, problem: str, accepted: str = '') -> None:
        self.field = field
        self.problem = problem
        self.accepted = accepted
        text = f'{field}: {problem}'
        if accepted:
            text += f' (accepted: {accepted})'
        super().__init__(text)


class Infeasible(Exception):
    """
    A well-formed request that no duration (or not the given one) makes safe.

    Parameters
    ----------
    message : str
        One line with the numbers.
    report : dict, optional
        The planner's findings (bound, exact, margins, ...) as plain data.

    """

    def __init__(self, message: str, report: Optional[dict] = None) -> None:
        super().__init__(message)
        self.report = report or {}
