"""Command-line flags generated from a dalewm config, and the config built back from them.

Why: a config field is declared once (its type, default and docstring in dalewm); ``orchestrator
train``, ``collect``, ``evaluate`` and ``diagnose`` get one flag per field from it, so a new field is a
new flag without an edit here. ``--max-steps-per-epoch`` is ``max_steps_per_epoch``; booleans are
``--x/--no-x``; a field given no flag keeps the config's default. A bad value is one InputError naming
the flag.
"""

from __future__ import annotations

import argparse
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

from pydantic import ValidationError

from dalewm.errors import InputError, field_named


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _base(annotation) -> tuple[Any, bool]:
    """(the annotation without None, whether None is allowed)."""
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        return (args[0] if len(args) == 1 else annotation), len(args) < len(get_args(annotation))
    return annotation, False


def _scalar(tp) -> Any:
    if tp in (int, float, str):
        return tp
    if get_origin(tp) is typing.Annotated:
        return _scalar(get_args(tp)[0])
    return None


def add_config_flags(parser: argparse.ArgumentParser, config: type, *, skip: tuple[str, ...] = (),
                     rename: dict[str, str] | None = None, required: tuple[str, ...] = (),
                     prefix: str = "") -> None:
    """One flag per scalar, Literal, bool or list-of-scalar field of ``config`` (nested configs are skipped:
    give them their own call with a ``prefix``); the help text is the field's docstring."""
    rename = rename or {}
    for name, info in config.model_fields.items():
        if name in skip:
            continue
        tp, optional = _base(info.annotation)
        default = None if info.is_required() else info.get_default(call_default_factory=True)
        text = " ".join((info.description or "").split()).replace("%", "%%")
        if default is not None and name not in required:
            text += f" (default: {default})"
        kw: dict[str, Any] = {"dest": prefix + name, "default": None, "help": text}
        names = [rename.get(name, flag(name))]
        if tp is bool:
            parser.add_argument(*names, action=argparse.BooleanOptionalAction, **kw)
            continue
        if get_origin(tp) is Literal:  # checked by the config, so a bad choice is one line like any other
            kw["metavar"] = "{" + ",".join(map(str, get_args(tp))) + "}"
        elif get_origin(tp) is list and _scalar(get_args(tp)[0]) is not None:
            kw.update(type=_scalar(get_args(tp)[0]), nargs="+", metavar=name.upper())
        elif _scalar(tp) is not None:
            kw["type"] = _scalar(tp)
        else:
            continue  # a nested config or a mapping: not a flag
        parser.add_argument(*names, required=name in required, **kw)


def add_solver_flags(parser, configs: dict[str, type], *, prefix: str, skip: tuple[str, ...] = (),
                     default: str | None = "", help: str | None = None) -> None:
    """``--solver KIND`` and one flag per setting of any of ``configs`` (kind -> config type) but ``skip``; a
    name that several solvers share (``--samples``) is one flag. ``solver_from_flags`` builds the chosen one.
    ``default`` "" is the first solver; None leaves ``--solver`` unset unless given."""
    default = next(iter(configs)) if default == "" else default
    parser.add_argument("--solver", default=default, metavar="{" + ",".join(configs) + "}",
                        help=help or f"the planning solver (default: {default}); its settings are the flags below")
    seen: list[str] = ["kind", *skip]
    for kind, config in configs.items():
        group = parser.add_argument_group(f"{kind} settings ({config.__module__}.{config.__name__}; shared "
                                          f"settings are listed under the first solver that has them)")
        add_config_flags(group, config, skip=tuple(seen), prefix=prefix)
        seen += [n for n in config.model_fields if n not in seen]


def solver_from_flags(args: argparse.Namespace, configs: dict[str, type], *, prefix: str, **values):
    """The chosen solver's config (``--solver``) from its flags; a flag of another solver is an InputError."""
    kind = args.solver
    if kind not in configs:
        raise InputError("--solver", kind, f"unknown solver; known: {', '.join(configs)}")
    config = configs[kind]
    names = {n for c in configs.values() for n in c.model_fields} - {"kind"}
    foreign = sorted(n for n in names - set(config.model_fields) if getattr(args, prefix + n, None) is not None)
    if foreign:
        raise InputError(flag(foreign[0]), str(getattr(args, prefix + foreign[0])),
                         f"not a setting of the {kind} solver (settings: "
                         f"{', '.join(flag(n) for n in config.model_fields if n != 'kind')})")
    return config_from_flags(args, config, prefix=prefix, **values)


def config_from_flags(args: argparse.Namespace, config: type, *, prefix: str = "",
                      rename: dict[str, str] | None = None, exclude: tuple[str, ...] = (), **values):
    """``config`` from the flags given (others keep their defaults, and so do the fields in ``exclude``,
    whose flags went elsewhere) and ``values``; a bad value is an InputError naming its flag."""
    rename = rename or {}
    given = {name: getattr(args, prefix + name) for name in config.model_fields
             if name not in exclude and getattr(args, prefix + name, None) is not None}
    given.update(values)
    try:
        return config(**given)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        name = str(err["loc"][0]) if err["loc"] else ""
        reason = str(err["msg"]).removeprefix("Value error, ")
        if err["type"] == "literal_error":
            reason = f"unknown {name.replace('_', ' ')}; known: {err['ctx']['expected']}"
        if not name:  # a check across fields names the field it is about
            name, reason = field_named(reason, config.model_fields)
            name = name or ""
        where = rename.get(name, flag(name)) if name else config.__name__
        value = given.get(name)
        raise InputError(where, "" if value is None else str(value), reason) from None
