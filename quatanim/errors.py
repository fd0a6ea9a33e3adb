"""Exceptions the library raises and the CLI turns into one-line messages and exit codes.

Every error a user can cause by giving bad input is a `QuatanimError`. Its `str()` is the
whole message the CLI prints after ``Error: ``, naming the file and the place:

- CSV:  ``walk.csv:12: column 'qw': expected a number, got 'abc'``
- glTF: ``Fox.glb: /accessors/3/count: 40 elements need 640 bytes, buffer view has 320``
"""

from __future__ import annotations


class QuatanimError(Exception):
    """Base class: anything the CLI reports as ``Error: ...`` with exit code 1."""

    exit_code = 1


class InputError(QuatanimError):
    """An input file could not be read or breaks a rule.

    Parameters
    ----------
    path : str
        The file, as the user named it.
    where : str or int or None
        The place: a 1-based line number (CSV), a JSON pointer such as
        ``/animations/0/samplers/2/output`` (glTF), or ``byte 20`` for a GLB offset.
    message : str
        What is wrong, and what was expected.
    """

    def __init__(
        self, path: str, where: str | int | None, message: str, *, code: str | None = None
    ) -> None:
        self.path = str(path)
        self.where = where
        self.message = message
        #: The `quatanim.validate` code this problem is, when it is one (else None).
        self.code = code
        super().__init__(self._format())

    def _format(self) -> str:
        if self.where is None or self.where == "":
            return f"{self.path}: {self.message}"
        if isinstance(self.where, int):
            # CSV style: FILE:ROW: message (like compilers, so editors can jump there).
            return f"{self.path}:{self.where}: {self.message}"
        return f"{self.path}: {self.where}: {self.message}"


class UnsupportedError(InputError):
    """Valid input that quatanim cannot process (e.g. a squad curve that is undefined)."""


class OptionError(QuatanimError):
    """Options that contradict each other or are out of range: a usage error (exit code 2).

    The message names the options as the command line spells them (``--fps``), since that
    is where users set them; the library raises it from the option objects themselves.
    """

    exit_code = 2


class OutputError(QuatanimError):
    """The output could not be written (or would overwrite an input without --in-place)."""
