"""Exception hierarchy. Every message says what is wrong and what to do next."""


class MetagenError(Exception):
    """Base class of every error metagen raises on purpose."""

    exit_code = 1


class ParameterError(MetagenError, ValueError):
    """A design, printer profile, template or option is invalid (the user's input)."""

    exit_code = 2

    def __init__(self, name: str, value, expected: str, hint: str = ""):
        self.name, self.value, self.expected = name, value, expected
        msg = f"invalid {name} = {value!r}: expected {expected}."
        if hint:
            msg += f" {hint}"
        super().__init__(msg)


class GeometryError(MetagenError):
    """The boolean kernel failed or produced an invalid solid."""


class ExportError(MetagenError):
    """An output could not be written."""


class SolverError(MetagenError):
    """A model solve failed in a way that cannot be reported as converged=False."""
