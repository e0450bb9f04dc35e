"""The one exception type for bad input: a file, a setting or a model that cannot be
used. Its message names the file, key and value and says what to do; the command line
prints it on one line and exits with code 2, never with a traceback."""

from __future__ import annotations


class MultigraspError(ValueError):
    """Bad input; the message says what is wrong and what to do."""
