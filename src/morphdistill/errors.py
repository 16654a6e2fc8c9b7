"""Errors shared across stages."""


class UsageError(Exception):
    """Bad user input: the CLI prints it as one line and exits with code 2."""
