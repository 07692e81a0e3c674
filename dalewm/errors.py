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


_UNION_MEMBERS = frozenset({"constrained-int", "constrained-float", "constrained-str", "int", "float", "str", "bool",
                            "none", "list", "dict"})


def location(parts, prefix: str = "") -> str:
    """``train.seeds[0]`` from pydantic's ``("train", "seeds", 0)`` under an optional prefix. The names
    pydantic gives the members of a plain union (``constrained-int``, ``dict[...]``) are not keys of
    the file and are left out."""
    out = prefix
    for part in parts:
        if isinstance(part, str) and not part.replace("-", "_").isidentifier() or part in _UNION_MEMBERS:
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out = f"{out}.{part}" if out else str(part)
    return out


def _model_at(model, parts):
    """The pydantic model that holds the last of ``parts`` (None where the path leaves models)."""
    from typing import get_args

    from pydantic import BaseModel

    def models_in(tp):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            return [tp]
        return [m for a in get_args(tp) for m in models_in(a)]

    current = model
    for part in parts:
        if current is None:
            return None
        if isinstance(part, int):
            continue
        info = current.model_fields.get(part) if isinstance(current, type) else None
        if info is None:
            return None
        found = models_in(info.annotation)
        current = found[0] if found else None
    return current


def field_named(reason: str, fields) -> tuple[str | None, str]:
    """(field, reason) where a check across fields names its field first (``epochs: must ...``,
    ``CEMConfig.elites must ...``, ``episodes must ...``); (None, reason) otherwise."""
    first = reason.split(" ", 1)[0]
    name = first.rstrip(":").rpartition(".")[2]
    if name not in fields:
        return None, reason
    return name, (reason[len(first):].strip() if first.endswith(":") else reason)


def input_error(where: str, exc, prefix: str = "", model=None) -> InputError:
    """The first error of a pydantic ``ValidationError`` as one InputError (file, field, reason);
    with ``model`` (the validated class), an unknown key's message lists the known ones."""
    err = exc.errors(include_url=False)[0]
    if err["type"] == "extra_forbidden" and model is not None:
        holder = _model_at(model, err["loc"][:-1])
        if holder is not None:
            return InputError(where, location(err["loc"], prefix),
                              f"unknown key; known: {', '.join(holder.model_fields)}")
    reason = str(err["msg"])
    loc = tuple(err["loc"])
    if reason.startswith("Value error, "):
        reason = reason[len("Value error, "):]
        holder = _model_at(model, loc) if model is not None else None
        if holder is not None:  # a model's own check: name the field it is about
            name, reason = field_named(reason, holder.model_fields)
            if name is not None:
                loc = (*loc, name)
    elif err["type"] in ("missing",):
        reason = "required key is missing"
    elif err["type"] == "union_tag_invalid":   # a tagged union (a solver's kind): name the tag, list the known
        ctx = err.get("ctx", {})
        reason = f"unknown kind {ctx.get('tag')!r}; known: {ctx.get('expected_tags')}"
    elif err["type"] == "extra_forbidden":
        reason = "unknown key"
    elif err["type"] == "literal_error":
        loc = tuple(p for p in loc if p != "[key]")
        noun = next((str(p) for p in reversed(loc) if isinstance(p, str) and not (p == loc[-1] and len(loc) > 1
                                                                                      and str(err["input"]) == p)), "value")
        noun = noun[:-1] if noun.endswith("s") else noun
        reason = f"unknown {noun} {err['input']!r}; known: {err['ctx']['expected']}"
    elif "input" in err and not isinstance(err["input"], dict):
        reason = f"{reason[0].lower()}{reason[1:]}, got {err['input']!r}"
    return InputError(where, location(loc, prefix), reason)
