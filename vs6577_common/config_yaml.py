"""The package's own YAML files (servo, path and arm model files) as a user writes them: a
number written ``1e-5`` or ``2E3`` is a number, as in YAML 1.2, not the string PyYAML's YAML 1.1
makes of it."""

from __future__ import annotations

import re
from typing import Any

import yaml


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
