"""How the built-in simulator's vehicle responds to commands: the configuration
:class:`VehicleDynamics`, the shipped presets and their loader.

``kind: ideal`` (the default) applies the commanded thrust and world-frame rate at once, as the
paper's plant does; ``kind: lagged`` applies them through first-order lags (``thrust_lag``,
``rate_lag``: the vehicle the compensation stage's ``control`` keys describe exactly,
controller/compensation.md); ``kind: rigid_body`` makes the quadrotor's attitude a rigid body driven by four
motors through an on-board rate controller and mixer (``vehicles/rigid_body.py``,
``vehicles/motors.py``, ``vehicles/mixer.py``, ``vehicles/rate_controller.py``). Either kind may
report its state late and noisy (``vehicles/state_sensing.py``). The masses, the link and the
thrust disturbance come from the mission or scenario; a preset gives the rest.

The file format (a mapping; units SI; ``preset`` first fills everything from a shipped preset, the
other keys then override single fields; without a preset the keys marked ``*`` are required and
the values shown for the others are their defaults)::

    preset: iris                      # ideal | iris | sitl-quad
    kind: rigid_body                  # ideal | lagged | rigid_body
    rate_lag: 0.0                     # s, lagged only: first-order lag of the world-frame rate
    thrust_lag: 0.0                   # s, lagged only: first-order lag of the thrust
    body:                             # required with rigid_body
      inertia: [Ixx, Iyy, Izz]        # * kg m^2, or a 3x3 matrix; about the quadrotor's CM, body FLU
      mass: 1.5                       # * kg, the preset vehicle's mass (rate step response only)
      angular_damping: 0.0            # 1/s, rotational air drag (angular deceleration per rad/s)
    motors:                           # required with rigid_body
      layout: x                       # x | +  (ArduPilot's motor order)
      arm_length: 0.25                # * m, centre to each rotor axis
      thrust_max: 7.07                # * N per rotor at full speed
      thrust_min: 0.0                 # N per rotor at idle
      yaw_moment_coeff: 0.06          # * m, rotor drag torque per unit thrust
      time_constant_up: 0.0125        # * s, rotor speed rising
      time_constant_down: 0.025       # * s, rotor speed falling
    mixer:
      yaw_headroom: 0.2               # fraction of the motor range always left to yaw
    rate_controller:                  # required with rigid_body
      gyro_filter_hz: 20.0            # Hz, 2-pole gyro low-pass (0: none)
      joint_torque_feedforward: true  # cancel the joint torque's reaction through the mixer
      loop_rate_hz: 400.0             # Hz, the on-board loop, rounded to whole physics steps
      roll:                           # * one axis's PID (AC_PID); body rate error to mixer input
        p: 0.135                      # * 1/(rad/s)
        i: 0.135                      # * 1/rad
        d: 0.0036                     # * s/rad
        imax: 0.5                     # * integrator bound (normalised mixer units)
        ff: 0.0                       # 1/(rad/s), feed-forward of the filtered target
        filt_target_hz: 0.0           # Hz, target low-pass FLTT (0: none)
        filt_error_hz: 0.0            # Hz, error low-pass FLTE
        filt_d_hz: 20.0               # Hz, derivative low-pass FLTD
      pitch: {...}                    # * the same keys
      yaw: {...}                      # * the same keys
    sensing:                          # every kind
      delay: 0.0                      # s, whole physics steps
      delay_jitter: 0.0               # s, whole physics steps, extra uniform delay per report
      position_noise: 0.0             # m, std per axis
      velocity_noise: 0.0             # m/s, std per axis
      attitude_noise: 0.0             # rad, std per axis (small body rotation)
      velocity_bias: [0.0, 0.0, 0.0]  # m/s, world frame

Errors are :class:`ParameterError` with the dotted key (``motors.time_constant_up``).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from aeromanip.controller.params import ParameterError, require_non_negative
from aeromanip.vehicles.mixer import MixerParams
from aeromanip.vehicles.motors import MotorParams
from aeromanip.vehicles.rate_controller import PidParams, RateControllerParams
from aeromanip.vehicles.rigid_body import RigidBodyParams
from aeromanip.vehicles.state_sensing import SensingParams

KINDS = ("ideal", "lagged", "rigid_body")
PRESET_DIR = Path(__file__).parent / "presets"
PRESETS = ("ideal", "iris", "sitl-quad")


@dataclass(frozen=True)
class VehicleDynamics:
    """The vehicle's dynamics (see the module docstring for the fields and their units).

    kind: ``"ideal"``, ``"lagged"`` or ``"rigid_body"``; body, motors, rate_controller: required
    with ``rigid_body`` (ignored otherwise); mixer: the on-board mixer's settings; sensing: delay,
    noise and bias of the reported state (every kind); name: the preset it came from, or ``""``;
    rate_lag, thrust_lag [s] >= 0: the first-order lags of ``lagged`` (0: at once; only with it).
    """

    kind: str = "ideal"
    body: RigidBodyParams | None = None
    motors: MotorParams | None = None
    mixer: MixerParams = field(default_factory=MixerParams)
    rate_controller: RateControllerParams | None = None
    sensing: SensingParams = field(default_factory=SensingParams)
    name: str = ""
    rate_lag: float = 0.0
    thrust_lag: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError("kind", f"expected one of {', '.join(KINDS)}, got {self.kind!r}")
        for name in ("rate_lag", "thrust_lag"):
            require_non_negative(name, getattr(self, name))
            if getattr(self, name) > 0.0 and self.kind != "lagged":
                raise ParameterError(name, f"only with kind lagged, got kind {self.kind}")
        if self.kind == "rigid_body":
            for name in ("body", "motors", "rate_controller"):
                if getattr(self, name) is None:
                    raise ParameterError(name, "required with kind rigid_body")

    @property
    def rigid(self) -> bool:
        return self.kind == "rigid_body"

    @property
    def lagged(self) -> bool:
        """Whether the commands act through first-order lags (kind ``lagged`` with a lag)."""
        return self.kind == "lagged" and (self.rate_lag > 0.0 or self.thrust_lag > 0.0)


IDEAL = VehicleDynamics(name="ideal")
"""Today's simulator: commands applied at once, the true state reported."""


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _dataclass_of(hint: Any) -> type | None:
    """The dataclass in ``hint`` (``X`` or ``X | None``), else None."""
    for h in (hint, *typing.get_args(hint)):
        if isinstance(h, type) and dataclasses.is_dataclass(h):
            return h
    return None


def _build(cls: type, data: object, prefix: str) -> Any:
    """A ``cls`` dataclass from the mapping ``data``; errors name ``prefix + key``."""
    if not isinstance(data, Mapping):
        raise ParameterError(prefix.rstrip(".") or cls.__name__, f"expected a mapping, got {data!r}")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name != "name"]
    unknown = [k for k in data if k not in names]
    if unknown:
        raise ParameterError(prefix + str(unknown[0]), f"unknown key; expected one of {', '.join(names)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        sub = _dataclass_of(hints[key])
        if sub is not None and value is not None:
            kwargs[key] = _build(sub, value, f"{prefix}{key}.")
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except ParameterError as e:
        raise ParameterError(prefix + e.name, e.message) from None
    except TypeError as e:  # a required key is missing
        missing = [f.name for f in dataclasses.fields(cls)
                   if f.name not in kwargs and f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING]
        if missing:
            raise ParameterError(prefix + missing[0], "required") from None
        raise ParameterError(prefix.rstrip(".") or cls.__name__, str(e)) from None


def _merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _preset_mapping(name: object) -> dict[str, Any]:
    if name not in PRESETS:
        raise ParameterError("preset", f"expected one of {', '.join(PRESETS)}, got {name!r}")
    with open(PRESET_DIR / f"{name}.yaml", encoding="utf-8") as f:
        data = yaml.safe_load(f)
    assert isinstance(data, dict), f"preset {name}: not a mapping"
    return data


def dynamics_from_mapping(section: object) -> VehicleDynamics:
    """The :class:`VehicleDynamics` of a file's ``dynamics:`` section: a preset name, or a mapping
    whose optional ``preset`` is filled in first and whose other keys override it."""
    if isinstance(section, str):
        section = {"preset": section}
    if not isinstance(section, Mapping):
        raise ParameterError("dynamics", f"expected a preset name or a mapping, got {section!r}")
    data = dict(section)
    name = ""
    if "preset" in data:
        name = str(data.pop("preset"))
        data = _merge(_preset_mapping(name), data)
    dyn = _build(VehicleDynamics, data, "")
    return dataclasses.replace(dyn, name=name) if name else dyn


def load_preset(name: str) -> VehicleDynamics:
    """The shipped preset ``name`` (one of :data:`PRESETS`)."""
    return dynamics_from_mapping({"preset": name})


__all__ = [
    "IDEAL", "KINDS", "PRESETS", "MixerParams", "MotorParams", "PidParams", "RateControllerParams",
    "RigidBodyParams", "SensingParams", "VehicleDynamics", "dynamics_from_mapping", "load_preset",
]
