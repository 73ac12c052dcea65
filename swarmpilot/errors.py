"""Project-wide exception types; every bad-input error derives from InputError."""


class InputError(ValueError):
    """Bad user input (a file, an argument, a message). The CLI prints it as one line."""


class ConfigError(InputError):
    """A configuration file is missing, malformed or inconsistent."""


class NotImplementedYet(RuntimeError):
    """A command or feature that does not exist yet; says so instead of pretending."""
