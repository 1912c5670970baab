"""Readable reference code and its compiled twins: the one switch between them.

Every component of neorl-torch has a readable reference (torch, torchrl, pymunk). Where a
measurement showed the need, it also has a compiled (numba) twin, held to the reference by
equality tests, which are the written contract between the two (docs/design.md, "Reference code
and compiled twins", lists every twin, its equality and its test). One setting picks between them
everywhere:

- ``"compiled"`` (the default): a component runs its compiled twin wherever one exists for the
  setup. Where the setup has none (a CUDA device, a callback that needs every batch, an option
  the kernels do not cover), the reference runs, and :func:`note_fallback` says so once per
  process, naming the component and the reason;
  (:func:`recording_fallbacks` collects these notes: a study writes them into its summary.md);
- ``"reference"``: the reference everywhere (several times slower; the same results, to the bit
  or to the reward level as the table says).

In Python the setting is the ``implementation=`` keyword of the engine, the OVF layer, the agent,
the trainer and the cheap baselines' run functions; a training config takes it as its
``implementation`` key; the environment variable ``NEORL_TORCH_IMPLEMENTATION`` sets the default
of a whole process and of the worker processes it starts, which is what the CLI's
``--implementation`` option sets. The older per-component names (``physics=`` of the engine,
``backend=`` of the OVF layer, ``lean=`` of the trainer and the baselines) still work as
deprecated aliases (:func:`from_alias`).

Importing this module loads nothing but the standard library.
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from collections.abc import Iterator

#: The two implementations of every component.
IMPLEMENTATIONS = ("compiled", "reference")

#: The environment variable that sets the default implementation of a process.
ENVIRONMENT_VARIABLE = "NEORL_TORCH_IMPLEMENTATION"

_LOG = logging.getLogger("neorl_torch.compiled")
_NOTED: set[tuple[str, str]] = set()
#: The lists of :func:`recording_fallbacks` blocks now open (innermost last).
_RECORDING: list[list[tuple[str, str]]] = []


def resolve(implementation: str | None = None, where: str = "implementation") -> str:
    """The implementation to use: ``implementation`` itself, else the process default.

    Args:
        implementation (str, optional): ``"compiled"``, ``"reference"`` or None (the value of
            :data:`ENVIRONMENT_VARIABLE` where it is set, else ``"compiled"``).
        where (str): the parameter's name, for the error.

    Raises:
        ValueError: a value (or the environment variable) that is neither implementation.
    """
    if implementation is None:
        value = os.environ.get(ENVIRONMENT_VARIABLE, "")
        if value == "":
            return "compiled"
        if value not in IMPLEMENTATIONS:
            raise ValueError(
                f"environment variable {ENVIRONMENT_VARIABLE} must be one of "
                f"{list(IMPLEMENTATIONS)} (or unset), got {value!r}"
            )
        return value
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(
            f"{where} must be one of {list(IMPLEMENTATIONS)} (or None for the default), got "
            f"{where}={implementation!r}"
        )
    return implementation


def from_alias(
    implementation: str | None, name: str, value: object, meaning: dict[object, str | None],
    stacklevel: int = 3,
) -> str | None:
    """Map a deprecated per-component switch onto ``implementation``, with a DeprecationWarning.

    Args:
        implementation (str, optional): the ``implementation`` argument given with it (None if
            not given).
        name (str): the old keyword (``"physics"``, ``"backend"``, ``"lean"``).
        value: its value; None when it was not given (nothing to map, no warning).
        meaning (dict): each allowed old value and the implementation it means (None: the
            default).
        stacklevel (int): the warning names the caller this many frames up (3: the caller of
            the function that calls this one).

    Returns:
        The implementation argument to resolve (None: the default).

    Raises:
        ValueError: an old value not in ``meaning``, or one that contradicts ``implementation``.
    """
    if value is None:
        return implementation
    if value not in meaning:
        raise ValueError(f"{name} must be one of {list(meaning)}, got {name}={value!r}")
    warnings.warn(
        f"{name}={value!r} is a deprecated alias; use implementation="
        f"{meaning[value]!r} (neorl_torch.compiled)", DeprecationWarning, stacklevel=stacklevel,
    )
    mapped = meaning[value]
    if implementation is not None and mapped is not None and implementation != mapped:
        raise ValueError(
            f"{name}={value!r} means implementation={mapped!r}, which contradicts "
            f"implementation={implementation!r}; give one of them"
        )
    return implementation if mapped is None else mapped


def note_fallback(component: str, reason: str) -> None:
    """Say once per process that ``component`` runs its reference instead of its compiled twin.

    A warning of the ``neorl_torch.compiled`` logger (printed to stderr when logging is not
    configured): ``"<component>: runs the reference code, not its compiled twin: <reason>"``.
    """
    for noted in _RECORDING:
        if (component, reason) not in noted:
            noted.append((component, reason))
    if (component, reason) in _NOTED:
        return
    _NOTED.add((component, reason))
    _LOG.warning("%s: runs the reference code, not its compiled twin: %s", component, reason)


@contextlib.contextmanager
def recording_fallbacks() -> Iterator[list[tuple[str, str]]]:
    """Collect the (component, reason) of every :func:`note_fallback` inside the block.

    Each once, in the order noted, also those already logged earlier in the process: a study
    chunk records what ran its reference and why, for the study's summary.md.
    """
    noted: list[tuple[str, str]] = []
    _RECORDING.append(noted)
    try:
        yield noted
    finally:
        _RECORDING.remove(noted)
