"""Errors that the command line turns into one clear line and exit code 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input (a file, an argument, a configuration field).

    ``where`` is the file or command-line argument, ``field`` the offending key (may be empty), and
    ``reason`` what is wrong; ``str()`` gives the one line the CLI prints.
    """

    def __init__(self, where: str, field: str, reason: str):
        self.where, self.field, self.reason = str(where), str(field), str(reason)
        super().__init__(str(self))

    def __reduce__(self):  # keep the class (and its three fields) across pickling, e.g. out of a Ray task
        return (InputError, (self.where, self.field, self.reason))

    def __str__(self) -> str:
        parts = [p for p in (self.where, self.field) if p]
        return ": ".join(parts + [self.reason])
