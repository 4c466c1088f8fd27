"""The sweep specification: a TOML file parsed into frozen, validated, typed objects.

Three modules: :mod:`~pipeline.sweep.spec.types` (the frozen objects, their constants and
:class:`SpecError`), :mod:`~pipeline.sweep.spec.validation` (:func:`load_spec`,
:func:`parse_spec`) and :mod:`~pipeline.sweep.spec.canonical` (the TOML serializer of the
canonical form whose sha256 is a run's identity). Every module of the package and the tests
import the names below from here.
"""

from __future__ import annotations

from pipeline.sweep.spec.types import (
    BUILTIN_THRESHOLD_VARIANTS,
    DRAG_LAWS,
    METHODS,
    REGION_NAMES,
    SWEPT_PARAMETERS,
    CascadeSpec,
    ClusterSpec,
    NebulaSpec,
    Restriction,
    SpecError,
    SweepSpec,
    default_error_groups,
)
from pipeline.sweep.spec.validation import load_spec, parse_spec

__all__ = [
    "BUILTIN_THRESHOLD_VARIANTS",
    "DRAG_LAWS",
    "METHODS",
    "REGION_NAMES",
    "SWEPT_PARAMETERS",
    "CascadeSpec",
    "ClusterSpec",
    "NebulaSpec",
    "Restriction",
    "SpecError",
    "SweepSpec",
    "default_error_groups",
    "load_spec",
    "parse_spec",
]
