"""The error type of the CLI: something the user can fix, printed as one line with exit code 2."""


class UserError(Exception):
    """Something the user can fix; printed as one line, exit code 2."""
