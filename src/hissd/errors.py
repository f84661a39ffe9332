"""The base of every error caused by a user's input (a name, a file, a config).

Each subclass carries a one-line message naming what was wrong and what was expected;
the command line prints it without a traceback.
"""


class HissdError(ValueError):
    """Bad input: an unknown name, a malformed file, a mismatched config."""
