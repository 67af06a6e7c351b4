"""The one command-line grammar of the package's entry points: `key=value` tokens. This module
declares a command (`Spec`: its keys with a type, default, allowed values, one-line help) and
writes its --help; cli_parse.py reads argv against it.

train composes its keys with OmegaConf (training/config.py) and borrows only the help makers
(`format_rows`, `compact`, `field_docs`: --help from its config dataclasses); every other entry
point declares a `Spec` and calls `cli_parse.parse`:

    SPEC = cli.Spec("python -m catwalk_jax.deploy.export", "Export a run to policy.npz.",
                    keys=(cli.Key("run", cli.STR, help="the run folder", required=True), ...))
    if cli_parse.print_help(SPEC, argv): return 0
    args = cli_parse.parse(SPEC, argv)    # raises cli.UsageError, one line
    args["run"], args.given, args.groups["terrain"]

A user mistake is one line naming the key, the bad value and what is allowed; entry points
print it as `error: ...` and exit with code 2 (`cli_parse.fail`). Nothing here imports JAX, so
--help and bad input answer at once.
"""
from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import math
import textwrap
import tokenize
from collections.abc import Callable, Sequence
from typing import Any

EXIT_USAGE = 2
HELP_FLAGS = ("-h", "--help")
WIDTH = 100


class UsageError(ValueError):
    """A user mistake on the command line; its message is one line."""


# ---------------------------------------------------------------------------------------------
# Value kinds: a parser from text and the name used in help and errors.


@dataclasses.dataclass(frozen=True)
class Kind:
    """How a value is read: `parse(text)` raises ValueError (or TypeError) on bad text."""

    name: str  # shown as the type in --help
    parse: Callable[[str], Any]
    expect: str = ""  # "expected ..." in errors (default: `name`)


def _bool(text: str) -> bool:
    value = text.strip().lower()
    if value not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
        raise ValueError(text)
    return value in ("true", "1", "yes", "on")


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def _literal(text: str) -> Any:
    """YAML (`true`, `null`, `[0.1, 0.2]`) or, failing that, a Python literal (`(0.1, 0.2)`,
    `None`, `1e-3`); lists become tuples (frozen configs hash them); else the text itself."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if isinstance(value, str):
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            value = text  # a bare word: a preset, a file name
    return _tuples(value)


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, (list, tuple)) else value


def floats(n: int, names: str) -> Kind:
    """`n` comma-separated finite numbers, e.g. floats(3, "vx,vy,yaw_rate")."""

    def parse(text: str) -> tuple[float, ...]:
        parts = tuple(_float(v) for v in text.split(","))
        if len(parts) != n:
            raise ValueError(text)
        return parts

    return Kind(names, parse, f"{n} numbers {names}")


def ints(names: str = "a,b,c") -> Kind:
    """Comma-separated integers (any count, at least one)."""

    def parse(text: str) -> tuple[int, ...]:
        parts = tuple(int(v) for v in text.split(",") if v.strip())
        if not parts:
            raise ValueError(text)
        return parts

    return Kind("int,...", parse, f"integers {names}")


STR = Kind("str", str, "text")
INT = Kind("int", int, "an integer")
FLOAT = Kind("float", _float, "a number")
BOOL = Kind("bool", _bool, "true or false")
LITERAL = Kind("value", _literal, "a YAML or Python literal")


# ---------------------------------------------------------------------------------------------
# The spec of a command.


@dataclasses.dataclass(frozen=True)
class Range:
    """Allowed numbers: lo/hi bounds (None: unbounded), open or closed."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        above = self.lo is None or (x > self.lo if self.lo_open else x >= self.lo)
        below = self.hi is None or (x < self.hi if self.hi_open else x <= self.hi)
        return above and below

    def __str__(self) -> str:
        lo = None if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
        hi = None if self.hi is None else f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return " and ".join(x for x in (lo, hi) if x) or "any"


POSITIVE, NON_NEGATIVE, AT_LEAST_1 = Range(0, lo_open=True), Range(0), Range(1)


@dataclasses.dataclass(frozen=True)
class Key:
    """One `name=value` key of a command."""

    name: str
    kind: Kind = STR
    default: Any = None
    help: str = ""
    choices: tuple = ()  # allowed values (after parsing); () any
    range: Range | None = None  # allowed numbers (each element of a tuple value)
    required: bool = False
    repeat: bool = False  # may be given several times: the value is a tuple, in order
    default_text: str = ""  # --help's default column when the default needs words
    aliases: tuple[str, ...] = ()  # other names accepted for this key
    metavar: str = ""  # the value's name in the usage line (default: the kind's, upper case)

    @property
    def placeholder(self) -> str:
        return self.metavar or ("true" if self.kind is BOOL else self.kind.name.upper())


@dataclasses.dataclass(frozen=True)
class Group:
    """`prefix.FIELD=VALUE` keys, e.g. `terrain.step_height=[0.05, 0.2]`."""

    prefix: str  # without the dot
    help: str
    fields: tuple[str, ...] = ()  # allowed FIELD names; () any
    kind: Kind = LITERAL


@dataclasses.dataclass(frozen=True)
class Spec:
    """A command: its keys, key groups, and the words --help adds."""

    prog: str  # "python -m catwalk_jax.deploy.play"
    summary: str  # one line
    keys: tuple[Key, ...]
    groups: tuple[Group, ...] = ()
    examples: tuple[str, ...] = ()  # argument lines after `prog`
    notes: str = ""  # a paragraph after the keys

    def key(self, name: str) -> Key | None:
        return next((k for k in self.keys if name == k.name or name in k.aliases), None)

    def names(self) -> list[str]:
        return [k.name for k in self.keys] + [f"{g.prefix}.FIELD" for g in self.groups]

    def listing(self, most: int = 12) -> str:
        """The key names for an error line; a long list is cut (--help has them all)."""
        names = self.names()
        cut = f", ... ({len(names) - most + 2} more; -h lists all)" if len(names) > most else ""
        return ", ".join(names[: most - 2] if cut else names) + cut


# ---------------------------------------------------------------------------------------------
# Help.


def show(value: Any) -> str:
    """A default as it is written on the command line: true, null, [1, 2], ''."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(show(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return "''" if value == "" else str(value)


def format_rows(rows: Sequence[tuple[str, str, str, str]], indent: int = 2) -> str:
    """(name, type, default, help) rows as aligned columns; long help wraps under itself."""
    if not rows:
        return ""
    w = [min(max(len(r[i]) for r in rows), cap) for i, cap in enumerate((34, 18, 20))]
    lead = indent + w[0] + w[1] + w[2] + 6
    out = []
    for name, kind, default, text in rows:
        head = f"{' ' * indent}{name:<{w[0]}}  {kind:<{w[1]}}  {default:<{w[2]}}  "
        if len(head) > lead and text:  # an overlong name or default: help on the next line
            out.append(head.rstrip())
            head = " " * lead
        body = textwrap.wrap(text, max(30, WIDTH - lead)) or [""]
        out.append((head + body[0]).rstrip())
        out += [" " * lead + line for line in body[1:]]
    return "\n".join(out)


def compact(title: str, pairs: Sequence[tuple[str, Any]], indent: int = 2) -> str:
    """A nested group on a few lines: its title, then `a=1  b=[0, 1]  ...` wrapped under it."""
    items = "  ".join(f"{name}={show(value)}" for name, value in pairs)
    body = textwrap.fill(items, WIDTH, initial_indent=" " * (indent + 4),
                         subsequent_indent=" " * (indent + 4), break_on_hyphens=False,
                         break_long_words=False)  # fmt: skip
    return f"{' ' * indent}{title}\n{body}"


def _key_rows(spec: Spec) -> list[tuple[str, str, str, str]]:
    rows = []
    for k in spec.keys:
        default = "(required)" if k.required else (k.default_text or show(k.default))
        extra = []
        if k.choices:
            extra.append("one of: " + ", ".join(str(c) for c in k.choices))
        if k.range is not None:
            extra.append(f"{k.range}")
        if k.repeat:
            extra.append("repeatable")
        if k.aliases:
            extra.append("also: " + ", ".join(k.aliases))
        text = k.help + (f" ({'; '.join(extra)})" if extra else "")
        rows.append((k.name, k.kind.name, default, text))
    for g in spec.groups:
        rows.append((f"{g.prefix}.FIELD", g.kind.name, "", g.help))
    return rows


def help_text(spec: Spec) -> str:
    """usage, summary, examples, every key with type, default and help, notes."""
    shown = [k for k in spec.keys if k.required] + [k for k in spec.keys if not k.required][:3]
    usage = " ".join(f"{k.name}={k.placeholder}" if k.required else f"[{k.name}=...]"
                     for k in shown)  # fmt: skip
    more = " [key=value ...]" if len(shown) < len(spec.keys) or spec.groups else ""
    parts = [f"usage: {spec.prog} {usage}{more}", "", spec.summary]
    if spec.examples:
        parts += ["", "examples:"] + [f"  {spec.prog} {e}" for e in spec.examples]
    parts += ["", "keys (key=value; bool: true/false):", format_rows(_key_rows(spec))]
    if spec.notes:
        parts += ["", textwrap.fill(" ".join(spec.notes.split()), WIDTH)]
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------
# Field docs of a dataclass, from its source: for help generated from config dataclasses.


def type_name(cls: type, f: dataclasses.Field) -> str:
    """A dataclass field's type in command-line words: [int,...], [float,float], float|null;
    `Any` with a number default (PPOHyper's leaves) is that number's type."""
    import typing

    hint = typing.get_type_hints(cls).get(f.name, f.type)
    default = field_default(f)
    if hint is Any and isinstance(default, (int, float)):
        return type(default).__name__
    text = hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")
    for old, new in (("Optional[Any]", "value"), ("tuple[", "["), (", ...]", ",...]"),
                     (", ", ","), (" | None", "|null"), ("NoneType", "null")):
        text = text.replace(old, new)
    return text


def field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def field_docs(cls: type) -> dict[str, str]:
    """{field: its doc} from `cls`'s source: a trailing `# comment`, else an attribute
    docstring (a string right after the field), else the comment lines right above it.
    Classes without source (built at run time) give {}."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    comments: dict[int, str] = {}  # line number -> comment text
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = source.splitlines()
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for i, node in enumerate(body):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        nxt = body[i + 1] if i + 1 < len(body) else None
        text = comments.get(node.end_lineno or node.lineno, "")
        if not text and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) \
                and isinstance(nxt.value.value, str):  # fmt: skip
            text = " ".join(nxt.value.value.split())
        if not text:
            above, n = [], node.lineno - 1
            while n >= 1 and lines[n - 1].strip().startswith("#"):
                above.insert(0, comments.get(n, ""))
                n -= 1
            text = " ".join(above)
        if text and not text.startswith(("fmt:", "type:", "noqa")):
            docs[node.target.id] = text
    return docs
