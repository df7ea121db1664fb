"""The CLI's user-facing error (its own module: the output-path checks raise it too, and
ridge_cli.main imports those, so neither imports the other for it)."""


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""
