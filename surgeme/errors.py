"""The one exception type for user mistakes: the CLI prints it as a single line and exits non-zero."""


class SurgemeError(Exception):
    """A problem with the user's input (a file, a flag, a folder), reported in one line, never a traceback."""
