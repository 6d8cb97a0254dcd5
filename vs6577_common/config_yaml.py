"""The package's own YAML files (servo, path and arm model files) as a user writes them: a
number written ``1e-5`` or ``2E3`` is a number, as in YAML 1.2, not the string PyYAML's YAML 1.1
makes of it; a file that cannot be read or is not YAML is one ``ConfigError`` naming it."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A file that cannot be read, is not text, or is not YAML; the message names it."""


class _Loader(yaml.SafeLoader):
    pass


# YAML 1.2's float (core schema) where 1.1 wants a dot: 1e-5, -2E+3
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load(text: str) -> Any:
    """``yaml.safe_load`` of text, with YAML 1.2's exponent floats."""
    return yaml.load(text, Loader=_Loader)


def read(path: str | Path, what: str) -> Any:
    """``load`` of a file; ConfigError "cannot read WHAT PATH: ...", "WHAT PATH is not a text
    file" or "WHAT PATH is not valid YAML: the problem at line L, column C"."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {p} is not a text file ({exc.reason} at byte {exc.start}): give YAML") from None
    try:
        return load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{what} {p} is not valid YAML: {exc.problem or exc.context}{where}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what} {p} is not valid YAML: {str(exc).splitlines()[0]}") from None
