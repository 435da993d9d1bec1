"""The error type every mfswarm part raises for bad input (a user's mistake, not a bug).

The ``mfswarm`` command turns it into a one-line message on stderr and exit code 2; the message
must name the problem and say what to do.
"""


class MfswarmError(Exception):
    """Bad input: a corrupt file, a wrong key, an impossible value, an unreachable link."""
