"""Scenario keyword arguments -> ``uavdc.v1.Scenario``: :func:`build_scenario`, and the field names
it accepts (:data:`SCENARIO_FIELDS`, :data:`PROPULSION_FIELDS`)."""

from __future__ import annotations

import operator
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._proto.uavdc.v1 import env_pb2 as pb

__all__ = ["build_scenario", "SCENARIO_FIELDS", "PROPULSION_FIELDS"]

#: Keyword arguments of :meth:`Client.create_group` that set ``Scenario`` fields.
SCENARIO_FIELDS: tuple[str, ...] = tuple(f.name for f in pb.Scenario.DESCRIPTOR.fields)
#: Keys of the ``propulsion={...}`` dictionary.
PROPULSION_FIELDS: tuple[str, ...] = tuple(f.name for f in pb.Propulsion.DESCRIPTOR.fields)


def _set_scalar(msg, fd, name: str, value: Any, where: str) -> None:
    try:
        if fd.type == fd.TYPE_BOOL:
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"expected a bool, got {type(value).__name__} {value!r}")
            value = bool(value)
        elif fd.type in (fd.TYPE_DOUBLE, fd.TYPE_FLOAT):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
                raise TypeError(f"expected a number, got {type(value).__name__} {value!r}")
            value = float(value)
        else:  # integer fields
            if isinstance(value, (bool, np.bool_)) or not hasattr(value, "__index__"):
                raise TypeError(f"expected an integer, got {type(value).__name__} {value!r}")
            value = operator.index(value)
            bits = 64 if fd.type in (fd.TYPE_UINT64, fd.TYPE_INT64) else 32
            if not 0 <= value < (1 << bits):
                raise ValueError(f"must be an unsigned {bits}-bit integer, got {value}")
        setattr(msg, name, value)
    except TypeError as e:
        raise TypeError(f"{where}.{name}: {e}") from None
    except ValueError as e:
        raise ValueError(f"{where}.{name}: {e}") from None


def _fill(msg, values: Mapping[str, Any], where: str, what: str) -> None:
    if not isinstance(values, Mapping):
        raise TypeError(f"{where}: expected a dict of {what} fields, got {type(values).__name__}")
    fields = msg.DESCRIPTOR.fields_by_name
    for name, value in values.items():
        fd = fields.get(name)
        if fd is None:
            raise TypeError(f"{where}: unknown field {name!r}; valid fields: {', '.join(fields)}")
        if value is not None:
            _set_scalar(msg, fd, name, value, where)


def _rows(items: Any, keys: tuple[str, ...], where: str) -> list[dict[str, Any]]:
    """Buildings or nodes given as dicts, as sequences in `keys` order, or as an (n, len(keys)) array."""
    if isinstance(items, np.ndarray):
        if items.ndim != 2 or items.shape[1] != len(keys):
            raise ValueError(
                f"{where}: expected an array of shape (n, {len(keys)}) with columns {keys}, got {items.shape}"
            )
        return [dict(zip(keys, map(float, row), strict=True)) for row in items]
    out = []
    for i, item in enumerate(items):
        if isinstance(item, Mapping):
            out.append(dict(item))
        else:
            seq = list(item)
            if len(seq) != len(keys):
                raise ValueError(f"{where}[{i}]: expected {len(keys)} values {keys}, got {len(seq)}")
            out.append(dict(zip(keys, seq, strict=True)))
    return out


def _explicit_map(value: Any) -> pb.ExplicitMap:
    if not isinstance(value, Mapping):
        raise TypeError(f"explicit_map: expected a dict with 'buildings' and 'nodes', got {type(value).__name__}")
    unknown = set(value) - {"buildings", "nodes"}
    if unknown:
        raise TypeError(f"explicit_map: unknown key(s) {sorted(unknown)}; valid keys: 'buildings', 'nodes'")
    m = pb.ExplicitMap()
    buildings = _rows(value.get("buildings", ()), ("x0", "y0", "x1", "y1", "height"), "explicit_map.buildings")
    for i, b in enumerate(buildings):
        _fill(m.buildings.add(), b, f"explicit_map.buildings[{i}]", "Building")
    for i, p in enumerate(_rows(value.get("nodes", ()), ("x", "y"), "explicit_map.nodes")):
        _fill(m.nodes.add(), p, f"explicit_map.nodes[{i}]", "Point")
    return m


def build_scenario(scenario: Mapping[str, Any], caller: str = "create_group") -> pb.Scenario:
    """A ``uavdc.v1.Scenario`` from keyword arguments named like its fields.

    ``propulsion`` is a dict of :data:`PROPULSION_FIELDS`; ``explicit_map`` a dict with
    ``buildings`` (dicts ``{x0, y0, x1, y1, height}``, 5-sequences or an (n, 5) array) and ``nodes``
    (dicts ``{x, y}``, pairs or an (n, 2) array). ``None`` leaves a field unset (model default).
    An unknown name raises :class:`TypeError`, a wrong type :class:`TypeError`, a value the field
    cannot hold :class:`ValueError`; the server validates the rest.
    """
    s = pb.Scenario()
    fields = pb.Scenario.DESCRIPTOR.fields_by_name
    for name, value in scenario.items():
        fd = fields.get(name)
        if fd is None:
            raise TypeError(
                f"{caller}() got an unexpected keyword argument {name!r}; "
                f"scenario fields are: {', '.join(SCENARIO_FIELDS)}"
            )
        if value is None:
            continue
        if name == "propulsion":
            p = value if isinstance(value, pb.Propulsion) else None
            if p is None:
                p = pb.Propulsion()
                _fill(p, value, "propulsion", "Propulsion")
            s.propulsion.CopyFrom(p)
        elif name == "explicit_map":
            s.explicit_map.CopyFrom(value if isinstance(value, pb.ExplicitMap) else _explicit_map(value))
        else:
            _set_scalar(s, fd, name, value, "scenario")
    return s
