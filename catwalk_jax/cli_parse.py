"""Reading a command line against its `cli.Spec`: `parse` turns `key=value` tokens into
`Parsed` values or raises a one-line `cli.UsageError` (unknown key with a suggestion, bad
value with what is allowed, missing required key); `print_help` answers -h/--help and `fail`
prints a mistake as `error: ...` and gives the exit code.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from catwalk_jax.cli import EXIT_USAGE, HELP_FLAGS, Group, Key, Spec, UsageError, help_text


@dataclasses.dataclass(frozen=True)
class Parsed:
    """Parsed values (every key, its default where not given) and group fields in order."""

    values: Mapping[str, Any]
    groups: Mapping[str, tuple[tuple[str, Any], ...]]
    given: frozenset[str]

    def __getitem__(self, name: str) -> Any:
        return self.values[name]


def wants_help(argv: Sequence[str]) -> bool:
    return any(a in HELP_FLAGS for a in argv)


def print_help(spec: Spec, argv: Sequence[str]) -> bool:
    """Print the spec's help and return True when argv asks for it (-h/--help)."""
    if wants_help(argv):
        print(help_text(spec))
        return True
    return False


def _suggest(name: str, names: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _not_key_value(spec: Spec, arg: str) -> UsageError:
    keys = spec.listing()
    if arg.startswith("-"):
        name, _, value = arg.lstrip("-").partition("=")
        key = spec.key(name)
        if key is not None:  # the old --flag grammar of some commands
            return UsageError(f"{arg!r}: options are key=value here, write "
                              f"{key.name}={value or key.placeholder}")  # fmt: skip
        return UsageError(f"unknown option {arg!r}; arguments are key=value with keys: {keys} "
                          f"(-h for help)")  # fmt: skip
    required = [k for k in spec.keys if k.required]
    if len(required) == 1:  # a bare word is most likely that key's value (an old positional)
        return UsageError(f"argument {arg!r} is not key=value; did you mean "
                          f"{required[0].name}={arg}? (-h for help)")  # fmt: skip
    return UsageError(f"argument {arg!r} is not key=value; keys: {keys} (-h for help)")


def _check(key: Key, value: Any, text: str) -> None:
    """UsageError when a parsed value is not among the choices or outside the range."""
    where = f"{key.name}={text!r}"
    if key.choices and value not in key.choices:
        allowed = ", ".join(str(c) for c in key.choices)
        raise UsageError(f"{where}: not one of {allowed}{_suggest(str(value), key.choices)}")
    if key.range is not None:
        numbers = value if isinstance(value, tuple) else (value,)
        if not all(x is None or key.range.contains(x) for x in numbers):
            raise UsageError(f"{where}: must be {key.range}")


def _parse_value(key: Key, text: str) -> Any:
    try:
        value = key.kind.parse(text)
    except (ValueError, TypeError):
        raise UsageError(f"{key.name}={text!r}: expected {key.kind.expect or key.kind.name}") \
            from None
    _check(key, value, text)
    return value


def _group_field(spec: Spec, name: str) -> tuple[Group, str] | None:
    prefix, dot, field = name.partition(".")
    group = next((g for g in spec.groups if g.prefix == prefix), None) if dot else None
    return None if group is None else (group, field)


def parse(spec: Spec, argv: Sequence[str]) -> Parsed:
    """`key=value` tokens -> Parsed; raises UsageError (one line) on the first mistake.

    A key given twice takes the last value (a `repeat` key collects them all); required keys
    must be given; group fields are checked against the group's field names when it lists them.
    """
    values: dict[str, Any] = {}
    groups: dict[str, list] = {g.prefix: [] for g in spec.groups}
    for arg in argv:
        name, sep, text = arg.partition("=")
        if not sep or not name or name.startswith("-"):
            raise _not_key_value(spec, arg)
        member = _group_field(spec, name)
        if member is not None:
            group, field = member
            if group.fields and field not in group.fields:
                raise UsageError(f"unknown key {name!r}{_suggest(field, group.fields)}; "
                                 f"{group.prefix}.FIELD takes: {', '.join(group.fields)}")
            try:
                groups[group.prefix].append((field, group.kind.parse(text)))
            except (ValueError, TypeError):
                raise UsageError(f"{name}={text!r}: expected {group.kind.expect}") from None
            continue
        key = spec.key(name)
        if key is None:
            raise UsageError(f"unknown key {name!r}{_suggest(name, spec.names())}; allowed: "
                             f"{spec.listing()}")  # fmt: skip
        value = _parse_value(key, text)
        if key.repeat:
            values[key.name] = values.get(key.name, ()) + (value,)
        else:  # the last one wins, as in train's overrides: appended arguments override
            values[key.name] = value
    for key in spec.keys:
        if key.required and key.name not in values:
            raise UsageError(f"{key.name}= is required: {key.help}")
    given = frozenset(values)
    for key in spec.keys:
        values.setdefault(key.name, () if key.repeat and key.default is None else key.default)
    return Parsed(values, {k: tuple(v) for k, v in groups.items()}, given)


def fail(err: Exception) -> int:
    """Print `error: <first line>` to stderr; returns EXIT_USAGE."""
    lines = str(err).strip().splitlines()
    print(f"error: {lines[0] if lines else type(err).__name__}", file=sys.stderr)
    return EXIT_USAGE
