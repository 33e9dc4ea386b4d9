"""User-facing errors: bad input gets a message naming the field and the allowed values (CLI exit code 2)."""


class UserInputError(ValueError):
    """Bad configuration, YAML, pattern file, checkpoint or CLI flag supplied by the user."""


class ConfigError(UserInputError):
    """A scenario or policy configuration failed validation."""


class PatternFileError(UserInputError):
    """A measured radiation-pattern file is malformed."""
