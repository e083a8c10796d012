"""Errors that stop a command with one line naming the file or key, the value and what
was expected, and the helpers that raise them."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import hydra
from hydra.errors import InstantiationException


class DatasetError(RuntimeError):
    """A dataset file is missing, unreadable or not in the expected format."""


class InputError(DatasetError, ValueError):
    """An input (an array or file given to the detector) of the wrong size, type or values:
    a :class:`DatasetError` for the commands and a ``ValueError`` for Python callers."""


class ConfigError(ValueError):
    """A config value is of the wrong type or out of range."""


def instantiate(config: Any, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate``, re-raising a :class:`ConfigError` or
    :class:`DatasetError` of the constructor as itself, and a ``ValueError`` or
    ``TypeError`` (a value out of range, a key the constructor does not take) as a
    :class:`ConfigError` prefixed by the config node (Hydra wraps them in an
    ``InstantiationException`` whose message holds a traceback-like chain)."""
    try:
        return hydra.utils.instantiate(config, **kwargs)
    except InstantiationException as error:
        cause = error.__cause__
        while isinstance(cause, InstantiationException):
            cause = cause.__cause__
        if isinstance(cause, ConfigError | DatasetError):
            raise cause from None
        if isinstance(cause, ValueError | TypeError):
            message = str(error)
            node = message.rpartition("full_key: ")[2].strip() if "full_key: " in message else ""
            raise ConfigError(f"{node}: {cause}" if node else str(cause)) from None
        raise


def require(condition: bool, key: str, value: Any, expected: str) -> None:
    """Raise a :class:`ConfigError` ``"<key>: expected <expected>, got <value>"`` unless
    ``condition`` holds."""
    if not condition:
        raise ConfigError(f"{key}: expected {expected}, got {value!r}")


def is_integer(value: Any) -> bool:
    """An int that is not a bool."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A finite int or float that is not a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


Result = TypeVar("Result")


def exit_on_bad_input(
    task: Callable[[], Result],
    errors: tuple[type[Exception], ...] = (DatasetError, ValueError),
) -> Result:
    """Run a command's ``task``; one of ``errors`` (bad input) ends it with one line
    ``error: ...`` on stderr and exit status 1 instead of a traceback."""
    try:
        return task()
    except errors as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)
