"""The derived fields of the channels (``Field.derived`` in :mod:`logs.channels`): exact
functions of a record's other fields, not stored in the log but computed by the reader with the
same arithmetic that computed them in the run (so a record read back equals the record written,
bit for bit). Storing them would cost a fifth of the log for no information."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import norm, scale
from aeromanip.logs import channels as ch

Derivation = Callable[[dict[str, Any]], None]


def _v3(x: Any) -> tuple[float, float, float]:
    return (x[0], x[1], x[2])


_NAN3 = [math.nan, math.nan, math.nan]


def _or_nan(value: Callable[[], tuple[float, float, float]]) -> list[float]:
    """The value, or NaNs where it is undefined (a zero-length link or thrust: not in a real run)."""
    try:
        return list(value())
    except (ZeroDivisionError, OverflowError):
        return list(_NAN3)


def _state(record: dict[str, Any]) -> None:
    """r = R e3 (a column of the attitude), n and w as :class:`VehicleState` computes them."""
    a = record["attitude"]
    s = VehicleState(_v3(record["quad_pos"]), _v3(record["quad_vel"]), _v3(record["load_pos"]),
                     _v3(record["load_vel"]), (_v3(a[0:3]), _v3(a[3:6]), _v3(a[6:9])))
    record.setdefault("thrust_dir", list(s.thrust_dir))
    if "link_dir" not in record:
        record["link_dir"] = _or_nan(lambda: s.link_dir)
    if "link_rate" not in record:
        record["link_rate"] = _or_nan(lambda: s.link_rate)


def _internals(record: dict[str, Any]) -> None:
    """n* = T*/|T*|, as the centre-of-mass law computes it (controller/cm_law.py)."""
    acc = _v3(record["acc_cmd"])
    if "thrust_dir_cmd" not in record:
        record["thrust_dir_cmd"] = _or_nan(lambda: scale(1.0 / norm(acc), acc))


DERIVATIONS: dict[str, Derivation] = {ch.STATE: _state, ch.INTERNALS: _internals}
"""Per topic, the function completing a decoded record with its derived fields."""


def complete(topic: str, record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with the derived fields of its channel added where missing."""
    derive = DERIVATIONS.get(topic)
    if derive is not None:
        derive(record)
    return record
