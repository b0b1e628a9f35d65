"""Configuration of system identification: identifiable arm constants, excitation, fit settings.

``pamarm/configs/identification.toml`` declares which constants of the arm model may be fitted,
each by a dotted name (``muscle.k``, ``muscle.neutral_contraction[2]``: section, key and, for a
vector, a 0-based index) with bounds ``lo..hi`` in the key's unit; the unit is checked against the
arm configuration's declaration. Fits run in a normalized box: each parameter's ``lo..hi`` maps
to ``0..1``. Reasons for the choice and which constants the data cannot pin: docs/identification.md.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.config import ConfigError, field_range, from_dict, param, read, to_dict
from pamarm.robot.arm_config import ArmConfig

_NAME = re.compile(r"^(?P<section>[a-z_]+)\.(?P<key>[a-z_0-9]+)(\[(?P<index>\d+)\])?$")


@dataclass(frozen=True)
class Parameter:
    """One fittable constant: ``name`` (dotted), bounds ``lo..hi``, ``unit`` (the key's unit), and
    ``identifiable``: False where the experiments are known not to pin it (docs/identification.md),
    so a fit never reports it as determined."""

    name: str
    lo: float
    hi: float
    unit: str
    identifiable: bool = True

    def normalize(self, value: float) -> float:
        """``value`` in the normalized box (``lo`` -> 0, ``hi`` -> 1)."""
        return (value - self.lo) / (self.hi - self.lo)

    def physical(self, x: float) -> float:
        """The physical value of the normalized coordinate ``x``."""
        return self.lo + x * (self.hi - self.lo)


@dataclass(frozen=True)
class ExciteConfig:
    """The identification experiments of ``pamarm excite`` (normalized pressures: 0 = p_min, 1 = p_max)."""

    experiments: tuple[str, ...] = param(
        ("steps", "chirp", "cocontraction", "ballistic", "hitting", "chirp_holdout"), source="design"
    )
    rest_s: float = param(0.3, unit="s", lo=0.0, hi=10.0, source="logged initial state at rest")
    step_hold_s: float = param(0.4, unit="s", lo=0.05, hi=10.0, source="a few settling times of fig:step")
    step_count: int = param(10, unit="1", lo=1, hi=1000, source="design")
    step_amplitude: float = param(0.3, unit="1", lo=0.0, hi=0.5, source="about 45 deg at mid co-contraction")
    cocontraction: float = param(0.5, unit="1", lo=0.0, hi=1.0, source="design")
    chirp_s: float = param(4.0, unit="s", lo=0.1, hi=600.0, source="design")
    chirp_f0: float = param(0.2, unit="Hz", lo=0.01, hi=20.0, source="design")
    chirp_f1: float = param(3.0, unit="Hz", lo=0.01, hi=20.0, source="design")
    chirp_amplitude: float = param(0.25, unit="1", lo=0.0, hi=0.5, source="design")
    holdout_f0: float = param(0.5, unit="Hz", lo=0.01, hi=20.0, source="design")
    holdout_f1: float = param(4.0, unit="Hz", lo=0.01, hi=20.0, source="design")
    sweep_s: float = param(3.0, unit="s", lo=0.1, hi=600.0, source="design")
    sweep_difference: float = param(0.15, unit="1", lo=0.0, hi=0.5, source="design")
    ballistic_hold_s: float = param(0.6, unit="s", lo=0.05, hi=10.0, source="design")
    ballistic_switches: int = param(4, unit="1", lo=1, hi=1000, source="design")
    ballistic_amplitude: float = param(0.3, unit="1", lo=0.0, hi=0.5, source="design")
    max_abs_q_deg: float = param(75.0, unit="deg", lo=1.0, hi=85.0, source="inside the 85 deg joint limit")


@dataclass(frozen=True)
class FitConfig:
    """Settings of the fit of ``pamarm identify`` (CMA-ES in the normalized box)."""

    holdout: tuple[str, ...] = param(("hitting", "chirp_holdout"), source="design")
    starts: int = param(3, unit="1", lo=1, hi=100, source="design")
    seed: int = param(0, unit="1", lo=0, hi=2**31 - 1, source="design")
    generations: int = param(40, unit="1", lo=1, hi=10_000, source="design")
    popsize: int = param(10, unit="1", lo=2, hi=1000, source="design")
    sigma0: float = param(0.15, unit="1", lo=1e-4, hi=1.0, source="design")
    weight_q: float = param(1.0, unit="1", lo=0.0, hi=1e6, source="design")
    weight_p: float = param(0.2, unit="1", lo=0.0, hi=1e6, source="design")
    q_scale_deg: float = param(1.0, unit="deg", lo=1e-6, hi=90.0, source="design")
    p_scale_bar: float = param(0.05, unit="bar", lo=1e-6, hi=10.0, source="design")
    min_periods: int = param(50, unit="control periods", lo=2, hi=10**7, source="design")
    polish_iterations: int = param(20, unit="1", lo=0, hi=10_000, source="design")
    fd_step: float = param(0.01, unit="1", lo=1e-6, hi=0.2, source="design")
    determined_rel: float = param(0.05, unit="1", lo=0.0, hi=10.0, source="design")
    optimum_loss_ratio: float = param(2.0, unit="1", lo=1.0, hi=1e6, source="design")
    noise_replicates: int = param(8, unit="1", lo=0, hi=10_000, source="design")


@dataclass(frozen=True)
class IdentificationConfig:
    """Identifiable parameters, excitation and fit settings."""

    parameters: tuple[Parameter, ...] = ()
    excite: ExciteConfig = field(default_factory=ExciteConfig)
    fit: FitConfig = field(default_factory=FitConfig)


@dataclass(frozen=True)
class _Sections:
    excite: ExciteConfig = field(default_factory=ExciteConfig)
    fit: FitConfig = field(default_factory=FitConfig)


def arm_key(name: str) -> tuple[type, dataclasses.Field[Any], int | None]:
    """The arm-configuration section class, field and index (None: a scalar) addressed by ``name``."""
    match = _NAME.match(name)
    if match is None:
        raise ConfigError(f"parameter {name!r}: expected SECTION.KEY or SECTION.KEY[i], e.g. muscle.k")
    sections = {f.name: f.type for f in dataclasses.fields(ArmConfig)}
    section = match["section"]
    if section not in sections:
        raise ConfigError(f"parameter {name!r}: unknown section {section!r}; allowed {sorted(sections)}")
    cls = type(getattr(ArmConfig(), section))
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if match["key"] not in fields:
        raise ConfigError(f"parameter {name!r}: unknown key; {section} has {sorted(fields)}")
    f = fields[match["key"]]
    index = None if match["index"] is None else int(match["index"])
    length = f.metadata.get("length")
    if (index is None) != (length is None) or (index is not None and not index < length):
        shape = "a scalar: no index" if length is None else f"a vector: index 0..{length - 1}"
        raise ConfigError(f"parameter {name!r}: {section}.{f.name} is {shape}")
    return cls, f, index


def parse_parameter(name: str, spec: Mapping[str, Any]) -> Parameter:
    """One ``[parameters]`` entry, checked against the arm configuration's key, unit and range."""
    cls, f, _index = arm_key(name)
    if not isinstance(spec, Mapping) or not {"lo", "hi", "unit"} <= set(spec) <= {
        "lo",
        "hi",
        "unit",
        "identifiable",
    }:
        raise ConfigError(
            f"parameters.{name!r}: expected {{ lo = ..., hi = ..., unit = ... [, identifiable = false] }}, "
            f"got {spec!r}"
        )
    lo, hi, unit = spec["lo"], spec["hi"], spec["unit"]
    identifiable = spec.get("identifiable", True)
    if not isinstance(identifiable, bool):
        raise ConfigError(f"parameters.{name!r}: identifiable must be true or false, got {identifiable!r}")
    if unit != f.metadata["unit"]:
        raise ConfigError(
            f"parameters.{name!r}: unit must be {f.metadata['unit']!r} (the arm key's), got {unit!r}"
        )
    key_lo, key_hi = field_range(cls, f.name)
    for bound in (lo, hi):
        if isinstance(bound, bool) or not isinstance(bound, int | float) or not np.isfinite(bound):
            raise ConfigError(f"parameters.{name!r}: lo and hi must be finite numbers, got {spec!r}")
        if (key_lo is not None and bound < key_lo) or (key_hi is not None and bound > key_hi):
            raise ConfigError(
                f"parameters.{name!r}: bounds must lie in the arm key's range [{key_lo}, {key_hi}] {unit}, "
                f"got lo = {lo}, hi = {hi}"
            )
    if not lo < hi:
        raise ConfigError(f"parameters.{name!r}: lo must be below hi, got lo = {lo}, hi = {hi}")
    return Parameter(name, float(lo), float(hi), unit, identifiable)


def _parse(data: dict[str, Any]) -> IdentificationConfig:
    specs = data.pop("parameters", {})
    if not isinstance(specs, Mapping):
        raise ConfigError(f"parameters: expected a table, got {specs!r}")
    sections = from_dict(_Sections, data)
    parameters = tuple(parse_parameter(name, spec) for name, spec in specs.items())
    return IdentificationConfig(parameters, sections.excite, sections.fit)


def load_identification_config(path: str | Path | None = None) -> IdentificationConfig:
    """Load ``pamarm/configs/identification.toml`` (or ``path``); errors name the file and the key."""
    return read(path, "identification.toml", _parse)


def matches(name: str, pattern: str) -> bool:
    """``name`` matches the glob ``pattern`` (``*`` and ``?`` are wildcards; brackets are literal indices)."""
    return fnmatch.fnmatchcase(name, pattern.replace("[", "[[]"))


def select(parameters: Sequence[Parameter], patterns: Sequence[str] | None) -> tuple[Parameter, ...]:
    """The parameters whose names match any glob in ``patterns`` (None: all), in declared order.

    Raises:
        ConfigError: a pattern matches no declared parameter.
    """
    if patterns is None:
        return tuple(parameters)
    for pattern in patterns:
        if not any(matches(p.name, pattern) for p in parameters):
            raise ConfigError(
                f"--params {pattern!r} matches no identifiable parameter; declared: "
                f"{[p.name for p in parameters]}"
            )
    return tuple(p for p in parameters if any(matches(p.name, pat) for pat in patterns))


def get_value(arm: ArmConfig, name: str) -> float:
    """The value of the constant ``name`` in ``arm``."""
    _cls, f, index = arm_key(name)
    value = getattr(getattr(arm, name.split(".")[0]), f.name)
    return float(value if index is None else value[index])


def with_values(arm: ArmConfig, names: Sequence[str], values: Sequence[float]) -> ArmConfig:
    """``arm`` with the constants ``names`` set to ``values`` (validated by ``from_dict``)."""
    data = to_dict(arm)
    for name, value in zip(names, values, strict=True):
        _cls, f, index = arm_key(name)
        table = data[name.split(".")[0]]
        if index is None:
            table[f.name] = float(value)
        else:
            table[f.name][index] = float(value)
    return from_dict(ArmConfig, data)
