"""Errors raised by the analytic core on bad input."""


class InvalidInput(ValueError):
    """A request field is malformed: the message names the field and what is accepted."""

    def __init__(self, field: str, problem: str, accepted: str = '') -> None:
        self.field = field
        self.problem = problem
        self.accepted = accepted
        text = f'{field}: {problem}'
        if accepted:
            text += f' (accepted: {accepted})'
        super().__init__(text)
