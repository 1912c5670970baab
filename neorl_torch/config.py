"""Strict typed configs: the machinery every config section of the package uses.

A config section is a dataclass whose fields carry their unit in a docstring; :func:`from_dict`
builds one from a YAML mapping, rejecting unknown keys and values of the wrong type, and the
``require_*`` checks raise :class:`ConfigError` naming the key (with its section), the value and
what is allowed. The sections themselves live with what they configure:
:class:`~neorl_torch.agent.config.AgentConfig` (the agent),
:class:`~neorl_torch.train.config.TrainConfig` (a training run) and
:class:`~neorl_torch.studies.spec.StudySpec` (a study). ``configs/*.yaml`` use the same field
names; :func:`config_path` finds a shipped config by its bare name.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import math
import re
import reprlib
import textwrap
import types
import typing
from pathlib import Path
from typing import Any

import yaml

#: Most runs of one arm or training, and most game minutes a run: past them a config passes
#: every other check and then runs for years (10**12 runs hung listing their files).
MAX_RUNS = 100_000
MAX_MINUTES = 1_000_000.0


class ConfigError(ValueError):
    """A configuration key or value is not allowed."""


class CheckpointError(ValueError):
    """A checkpoint file is damaged, unreadable, or belongs to another setup."""


def from_dict(cls: type, data: dict[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` from a dict, recursively, rejecting unknown keys."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'} must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    unknown = [k for k in data if k not in fields]
    if unknown:
        prefix = f"{where}." if where else ""
        key = unknown[0] if isinstance(unknown[0], str) and len(unknown[0]) <= 60 \
            else shown(unknown[0])
        raise ConfigError(
            f"unknown key {prefix}{key}; allowed keys{' in ' + where if where else ''}: "
            f"{sorted(fields)}"
        )
    values = {}
    for key, value in data.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            value = from_dict(hint, value or {}, f"{where}.{key}" if where else key)
        else:
            value = _coerce(f"{where}.{key}" if where else key, value, hint)
        values[key] = value
    return cls(**values)


def shipped_configs() -> list[str]:
    """The names of the configs shipped with the package (``configs/*.yaml`` of the repository)."""
    from importlib import resources

    return sorted(
        entry.name[: -len(".yaml")]
        for entry in resources.files("neorl_torch.configs").iterdir()
        if entry.name.endswith(".yaml")
    )


def config_path(name_or_path: str | Path) -> Path:
    """The YAML file a config argument names: a path to a file, or a shipped config's bare name.

    A bare name (no folder, no suffix, e.g. ``quickstart``) that is not a file here resolves to
    the config of that name shipped with the package, so ``neorl-torch study quickstart`` works
    outside a clone. Raises :class:`ConfigError` for a missing file or an unknown name.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    text = str(name_or_path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"config file {text!r} is not a regular file (a device, a pipe or a "
                          f"socket); a config is a YAML text file")
    if path.suffix == "" and "/" not in text and "\\" not in text:
        from importlib import resources

        shipped = resources.files("neorl_torch.configs") / f"{text}.yaml"
        if shipped.is_file():
            return Path(str(shipped))
        raise ConfigError(
            f"config {text!r} is neither a file nor a shipped config; shipped configs: "
            f"{shipped_configs()}"
        )
    raise ConfigError(f"config file {text!r} does not exist")


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping strictly; every problem raises :class:`ConfigError` naming the file.

    A missing, unreadable, binary or empty file, invalid YAML (with its line and column), a key
    given twice in one mapping (YAML would let the last one win silently) and a document that is
    not a mapping are all refused. ``path`` may also be a shipped config's bare name
    (:func:`config_path`).
    """
    if Path(path).is_dir():
        raise ConfigError(f"config file {str(path)!r} is a directory, not a YAML file")
    path = config_path(path)
    where = str(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ConfigError(f"config file {where!r} cannot be read: {error.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"config file {where!r} is not UTF-8 text (byte {error.start} is "
            f"{raw[error.start]:#04x}); a config is a YAML text file"
        ) from None
    if "\0" in text:
        raise ConfigError(f"config file {where!r} holds NUL bytes; a config is a YAML text file")
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass
    except RecursionError:
        raise ConfigError(f"{where}: the document nests more than {MAX_YAML_DEPTH} levels "
                          f"deep; a config nests a few") from None
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        problem = error.problem or error.context or "invalid YAML"
        if error.context and error.problem:
            problem = f"{problem} ({error.context})"
        at = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ConfigError(f"{where}{at}: invalid YAML: {problem}") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"{where}: invalid YAML: {error}") from None
    if data is None:
        raise ConfigError(f"config file {where!r} is empty; it must hold a mapping of keys")
    _check_yaml_size(data, where)
    if not isinstance(data, dict):
        raise ConfigError(
            f"config file {where!r} must hold a mapping of keys, got a {type(data).__name__}"
        )
    return data


def field_docs(cls: type) -> dict[str, str]:
    """The string under each field of a dataclass, joined to one line (as tyro reads them).

    Scripts' ``--help`` and ``docs/configs.md`` show them.
    """
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


#: Most levels of nesting and most values (aliases expanded) a config may hold: a config nests
#: a few levels and holds hundreds of values; a YAML alias bomb ("billion laughs") holds a few
#: lines that expand to billions.
MAX_YAML_DEPTH = 50
MAX_YAML_VALUES = 100_000


def _check_yaml_size(data: Any, where: str) -> None:
    """Refuse a document nested deeper than MAX_YAML_DEPTH or of more than MAX_YAML_VALUES values.

    Aliases are counted once per use (as everything that reads the config would expand them);
    the walk stops at the limit, so a bomb costs no more than a config of that size.
    """
    count = 0
    stack: list[tuple[Any, int]] = [(data, 1)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_YAML_VALUES:
            raise ConfigError(
                f"{where}: the document holds more than {MAX_YAML_VALUES:,} values once its "
                f"aliases (*name) are expanded; a config holds far fewer"
            )
        if depth > MAX_YAML_DEPTH:
            raise ConfigError(f"{where}: the document nests more than {MAX_YAML_DEPTH} levels "
                              f"deep; a config nests a few")
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
            count += len(node)
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node)


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping.

    It also reads ``1e30`` and ``1e-9`` as floats (YAML 1.1, PyYAML's, needs a dot: ``1.0e30``),
    as YAML 1.2 and people do.
    """


_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _strict_mapping(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    first: dict[Any, Any] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue  # "<<: *base" may be overridden by the mapping's own keys
        key = loader.construct_object(key_node, deep=True)
        try:
            seen = first.get(key)
        except TypeError:  # an unhashable key (a list or a mapping)
            raise yaml.constructor.ConstructorError(
                "while reading a mapping", node.start_mark,
                f"a key must be a plain value, got {key!r}", key_node.start_mark,
            ) from None
        if seen is not None:
            raise yaml.constructor.ConstructorError(
                None, None,
                f"duplicate key {key!r} (first given on line {seen.line + 1}); give each key once",
                key_node.start_mark,
            )
        first[key] = key_node.start_mark
    loader.flatten_mapping(node)  # merge keys, as SafeLoader does
    return loader.construct_mapping(node, deep=True)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _strict_mapping)


def to_dict(config: Any) -> dict[str, Any]:
    """A dataclass config as plain dicts and lists (for YAML, hparams, comparisons)."""
    return dataclasses.asdict(config)


# ---------------------------------------------------------------------- checks
def is_number(value: Any) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


_SHOWN = reprlib.Repr()
_SHOWN.maxlevel, _SHOWN.maxdict, _SHOWN.maxlist, _SHOWN.maxtuple = 3, 4, 6, 6
_SHOWN.maxstring, _SHOWN.maxlong, _SHOWN.maxother = 60, 40, 60


def shown(value: Any) -> str:
    """``repr(value)`` cut short for an error message (a YAML alias bomb stays a line).

    Built by :mod:`reprlib`, which never writes out more than it shows.
    """
    return _SHOWN.repr(value)


def _coerce(name: str, value: Any, hint: Any) -> Any:
    """Light type checking of YAML scalars and lists against the field's annotation."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)  # NaN and inf too: each field's range check names what is allowed
    if hint is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if hint is bool and isinstance(value, bool):
        return value
    if hint is str and isinstance(value, str):
        return value
    if hint is bool and isinstance(value, bool):
        return value
    if origin is list and isinstance(value, (list, tuple)):
        return [_coerce(f"{name}[{i}]", v, args[0]) for i, v in enumerate(value)]
    if origin is dict and isinstance(value, dict):
        return dict(value)
    wanted = getattr(hint, "__name__", str(hint))
    raise ConfigError(f"{name} must be {wanted}, got {shown(value)}")


def require_choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ConfigError(f"{name} must be one of {list(allowed)}, got {shown(value)}")


def require_integer(name: str, value: Any, low: int) -> None:
    """Raise :class:`ConfigError` unless ``value`` is an integer >= ``low``."""
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ConfigError(f"{name} must be an integer >= {low}, got {name}={shown(value)}")


def require_range(
    name: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False
) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a number in the interval from low to high."""
    ok = is_number(value)
    ok = ok and (value > low if low_open else value >= low)
    ok = ok and (value < high if high_open else value <= high)
    if not ok:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ConfigError(f"{name} must be a number in {interval}, got {name}={shown(value)}")


def require_device(name: str, value: Any) -> None:
    """Raise :class:`ConfigError` unless ``value`` names a torch device this machine has.

    Allowed: ``"cpu"``, ``"cuda"`` and ``"cuda:N"`` for a CUDA device N that is present, so a
    mistyped or absent device is refused before any work starts rather than inside it.
    """
    import re

    if not isinstance(value, str) or not (value == "cpu" or re.fullmatch(r"cuda(:\d+)?", value)):
        raise ConfigError(f"{name} must be 'cpu' or a CUDA device ('cuda', 'cuda:1'), got "
                          f"{shown(value)}")
    if value == "cpu":
        return
    import torch

    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    index = int(value.split(":")[1]) if ":" in value else 0
    if index >= count:
        have = f"{count} CUDA device(s) (cuda:0 to cuda:{count - 1})" if count else \
            "no CUDA device (torch.cuda.is_available() is False)"
        raise ConfigError(f"{name} {value}: this machine has {have}; use --device cpu")
