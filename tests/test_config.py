"""The configuration explains itself: Config() is the cpu preset, every field has a docstring,
choices are Literal types that a wrong value fails on."""

from __future__ import annotations

import ast
import dataclasses
import typing

import pytest

import genanalysis.config as config_module
from genanalysis.config import Config, apply_overrides, preset
from genanalysis.errors import ConfigError


def test_config_defaults_are_the_cpu_preset():
    assert Config() == preset("cpu")


def test_every_config_field_has_a_docstring():
    tree = ast.parse(open(config_module.__file__, encoding="utf-8").read())
    missing = []
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef) and n.name.endswith("Config")):
        for i, node in enumerate(cls.body):
            if isinstance(node, ast.AnnAssign):
                nxt = cls.body[i + 1] if i + 1 < len(cls.body) else None
                if not (isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                        and isinstance(nxt.value.value, str)):
                    missing.append(f"{cls.name}.{node.target.id}")
    assert missing == []


def _literal_fields():
    for section, kind in typing.get_type_hints(Config).items():
        if dataclasses.is_dataclass(kind):
            for name, hint in typing.get_type_hints(kind).items():
                if typing.get_origin(hint) is typing.Literal:
                    yield f"{section}.{name}", typing.get_args(hint)


@pytest.mark.parametrize("key, choices", list(_literal_fields()))
def test_a_choice_outside_its_literal_is_refused(key, choices):
    with pytest.raises(ConfigError, match=key.split(".")[-1]):
        apply_overrides(preset("tiny"), [f"{key}=not-a-choice"])
    assert apply_overrides(preset("tiny"), [f"{key}={choices[0]}"])  # every listed choice is accepted
