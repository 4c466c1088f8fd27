"""Registries of named model choices (regions, drag laws, threshold variants)."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Protocol, TypeVar


class Named(Protocol):
    @property
    def name(self) -> str: ...


T = TypeVar("T", bound=Named)


def by_name(*items: T) -> Mapping[str, T]:
    """A read-only registry of ``items`` keyed by their ``name``, in the given order."""
    return MappingProxyType({item.name: item for item in items})


def lookup(registry: Mapping[str, T], name: str, what: str) -> T:
    """``registry[name]``; ``ValueError`` naming ``what`` and the valid choices otherwise."""
    try:
        return registry[name]
    except (KeyError, TypeError):
        choices = ", ".join(repr(k) for k in registry)
        raise ValueError(f"unknown {what} {name!r}; valid choices: {choices}") from None
