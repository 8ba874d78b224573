"""Errors that end a command with one sentence for the user instead of a traceback."""


class UserError(Exception):
    """A mistake of the user's (bad file, bad option, bad value): printed as one sentence, exit 2."""
