"""The package's one error type for bad input."""


class EhaarmError(ValueError):
    """Bad input: a parameter, a name, a file, an initial state. The message is one line that
    says what is wrong and how to fix it; the CLI prints it and exits with code 2."""
