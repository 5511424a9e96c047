"""The error type of the CLI: something the user can fix, printed as one line with exit code 2."""


class UserError(Exception):
    """Something the user can fix; printed as one line, exit code 2."""


def positive_int(text: str) -> int:
    """argparse type: a whole number above zero, else a one-line usage error."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be positive")
    return value
