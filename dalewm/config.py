"""The base of every typed configuration in dalewm: frozen, closed and self-documenting.

Why one base: the science owns its configurations (collection, training, planning, diagnostics), and
every outer layer (sweep files, job records, Ray workers, command-line flags) carries these same
types instead of copies. Unknown keys are errors, instances are immutable and hashable, and each
field's docstring is its description (pydantic reads it), so a JSON Schema, the sweep
documentation and the command-line help all come from the one declaration.

Inner code constructs configs with keyword arguments and gets a ``ValueError`` (pydantic's
``ValidationError``) for a bad value; the edges (sweep files, the command line) validate strictly
and turn the first error into an ``InputError`` naming file, field and reason
(``dalewm.errors.input_error``).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Config(BaseModel):
    """A frozen, closed configuration whose field docstrings are its documentation."""

    model_config = ConfigDict(frozen=True, extra="forbid", use_attribute_docstrings=True)

    def to_dict(self) -> dict:
        """JSON-able values, in field order (what job ids hash and records store)."""
        return self.model_dump(mode="json")
