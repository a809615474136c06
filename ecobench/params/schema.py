"""Pydantic schema of the parameter-set file (docs/method.md §11).

Keys carry their units (``mass_kg``, ``tau_s``); values are SI except where the unit in the name
says otherwise (the efficiency paraboloid is in rpm and Nm, as the thesis publishes it). Unknown
keys, wrong types and out-of-range values are refused when the file is read, with the key's path.
The key names are a public contract: add keys freely, rename none without a migration.

Each section may carry ``provenance`` (written by the fit command that produced it) and
``sources`` (key -> citation, used by the presets to say where every number came from).
"""

from __future__ import annotations

from typing import Annotated, Any

import math

from pydantic_core import PydanticCustomError
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, field_validator, model_validator

SCHEMA_VERSION = 1
#: the schema versions this ecobench reads
SCHEMA_VERSIONS = (1,)


def _refuse(message: str) -> PydanticCustomError:
    """A validation error whose message is ours alone (no "Value error, " prefix)."""
    return PydanticCustomError("ecobench_value", "{message}", {"message": message})


def _real(value: Any) -> Any:
    """A number, not a boolean nor text (TOML ``true`` / ``"150"`` are typing mistakes, not values);
    integers stay accepted for real-valued keys (``mass_kg = 150``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not _is_numpy_number(value):
        raise _refuse(f"expected a number, got {type(value).__name__} {value!r}"[:120])
    value = float(value)
    if not math.isfinite(value):
        raise _refuse(f"expected a finite number, got {value}")
    return value


def _whole(value: Any) -> Any:
    """A whole number: not a boolean, text nor a fraction."""
    if isinstance(value, bool) or not isinstance(value, int) and not _is_numpy_integer(value):
        raise _refuse(f"expected a whole number, got {type(value).__name__} {value!r}"[:120])
    return int(value)


def _is_numpy_number(value: Any) -> bool:
    return type(value).__module__ == "numpy" and hasattr(value, "dtype") and value.dtype.kind in "iuf"


def _is_numpy_integer(value: Any) -> bool:
    return type(value).__module__ == "numpy" and hasattr(value, "dtype") and value.dtype.kind in "iu"


def bounded(low: float, high: float, unit: str, reason: str):
    """A range check whose message says why the range is what it is."""
    def check(value: float) -> float:
        if not low <= value <= high:
            raise _refuse(f"{value:g} {unit} is outside {low:g} to {high:g} {unit}: {reason}")
        return value
    return AfterValidator(check)


#: a finite real number (refuses booleans, text, inf and nan)
Real = Annotated[float, BeforeValidator(_real)]
#: a whole number (refuses booleans, text and fractions)
Whole = Annotated[int, BeforeValidator(_whole)]

Positive = Annotated[Real, Field(gt=0)]
NonNegative = Annotated[Real, Field(ge=0)]
Fraction = Annotated[Real, Field(ge=0, le=1)]


class Strict(BaseModel):
    """Base of every table: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class Provenance(Strict):
    """Where a section came from: command line, input file and hash, version, time, quality."""

    command: str
    input_file: str | None = None
    input_sha256: str | None = None
    ecobench_version: str
    created_utc: str
    quality: dict[str, float | int | str | bool] = Field(default_factory=dict)


class Section(Strict):
    """Common keys of every table."""

    provenance: Provenance | None = None
    sources: dict[str, str] = Field(default_factory=dict)


class LookupTable(Strict):
    """A 1-D lookup table ``y(x)``, linearly interpolated.

    Evaluation outside ``[x[0], x[-1]]`` is allowed up to ``extrapolation_margin`` (in x units),
    where the end value is held; further out it is refused (see :mod:`ecobench.models.lookup`).
    """

    x: list[Real] = Field(min_length=2)
    y: list[Real] = Field(min_length=2)
    x_name: str = "temperature_c"
    y_name: str = "value"
    extrapolation_margin: NonNegative = 5.0

    @model_validator(mode="after")
    def _check(self) -> LookupTable:
        if len(self.x) != len(self.y):
            raise ValueError(f"x has {len(self.x)} values but y has {len(self.y)}")
        if any(b <= a for a, b in zip(self.x, self.x[1:])):
            raise ValueError("x must be strictly increasing")
        return self


class Vehicle(Section):
    """Longitudinal vehicle model (docs/method.md §1)."""

    name: str = ""
    mass_kg: Positive
    frontal_area_m2: Positive
    drag_coefficient: Positive
    air_density_kg_m3: Positive
    wheel_radius_m: Positive
    rolling_mu0: NonNegative
    rolling_mu1_s2_per_m2: NonNegative = 0.0
    gravity_mps2: Positive = 9.81
    torque_min_nm: Annotated[Real, Field(le=0)]
    torque_max_nm: Positive
    speed_min_mps: NonNegative = 0.0
    speed_max_mps: Positive
    wind_speed_mps: Real = 0.0
    wind_angle_rad: Real = 0.0

    @model_validator(mode="after")
    def _check(self) -> Vehicle:
        if self.speed_min_mps >= self.speed_max_mps:
            raise ValueError("speed_min_mps must be below speed_max_mps")
        return self


class OcvTable(Strict):
    """Open-circuit voltage of the pack versus state of charge."""

    soc: list[Fraction] = Field(min_length=2)
    volts: list[Positive] = Field(min_length=2)

    @model_validator(mode="after")
    def _check(self) -> OcvTable:
        if len(self.soc) != len(self.volts):
            raise ValueError(f"soc has {len(self.soc)} values but volts has {len(self.volts)}")
        if any(b <= a for a, b in zip(self.soc, self.soc[1:])):
            raise ValueError("soc must be strictly increasing")
        return self


class Battery(Section):
    """Thevenin battery pack model with one RC pair (docs/method.md §2)."""

    voltage_nominal_v: Positive
    capacity_ah: Positive
    r0_ohm: NonNegative
    r1_ohm: NonNegative
    c1_f: Positive
    ocv_table: OcvTable | None = None
    cell: str = ""
    cells_series: Annotated[Whole, Field(ge=1)] | None = None
    cells_parallel: Annotated[Whole, Field(ge=1)] | None = None
    soc_min: Fraction = 0.0
    current_max_a: Positive | None = None
    temperature_c: Real = 25.0
    #: multiplier of r0 (and r1) versus cell temperature, 1.0 at 25 C (Table 3.4)
    resistance_factor_table: LookupTable | None = None
    #: multiplier of the capacity versus cell temperature, 1.0 at 25 C (Table 3.4)
    capacity_factor_table: LookupTable | None = None
    #: fixed efficiency of the pack in the constant-efficiency plant (Table 3.5, fourth column)
    constant_efficiency: Annotated[float, Field(gt=0, le=1)] | None = None
    #: true: the capacity factor follows the pack temperature during a trip (else: taken at the start)
    capacity_follows_temperature: bool | None = None


class Inverter(Section):
    """Three-phase MOSFET inverter losses (docs/method.md §2, thesis §3.2.2)."""

    device: str = ""
    devices: Annotated[Whole, Field(ge=1)] = 6
    rds_on_ohm: NonNegative
    switching_frequency_hz: NonNegative
    switching_energy_on_j: NonNegative = 0.0
    switching_energy_off_j: NonNegative = 0.0
    diode_voltage_v: NonNegative = 0.0
    diode_resistance_ohm: NonNegative = 0.0
    temperature_c: Real = 25.0
    #: R_ds_on in ohm versus junction temperature (Table 3.4)
    rds_on_table: LookupTable | None = None
    #: fixed efficiency of the inverter in the constant-efficiency plant (Table 3.5, fourth column)
    constant_efficiency: Annotated[float, Field(gt=0, le=1)] | None = None


class Efficiency(Section):
    """Paraboloid motor efficiency model eta = B0 - B1 (n - n_c)^2 - B2 (T - T_c)^2 (docs/method.md §3)."""

    b0_pct: Annotated[Real, Field(gt=0, le=100)]
    b1_per_rpm2: NonNegative
    b2_per_nm2: NonNegative
    speed_center_rpm: Real
    torque_center_nm: Real
    floor_pct: Annotated[Real, Field(ge=0, lt=100)] = 5.0
    rms_error_pct: NonNegative | None = None
    b0_pct_stderr: NonNegative | None = None
    b1_per_rpm2_stderr: NonNegative | None = None
    b2_per_nm2_stderr: NonNegative | None = None
    speed_center_rpm_stderr: NonNegative | None = None
    torque_center_nm_stderr: NonNegative | None = None
    #: parameter correlation matrix in the order b0, b1, b2, speed_center, torque_center
    correlation: list[list[Real]] | None = None
    region: str = "motoring"
    #: how the paraboloid was fitted: "nonlinear" (all five parameters) or "centroid" (thesis)
    method: str = "nonlinear"
    #: number of map points the fit used
    n_points: Annotated[Whole, Field(ge=0)] | None = None
    #: error analysis (surface - map, percentage points) over every map point of the region
    mean_error_pct: Real | None = None
    max_abs_error_pct: NonNegative | None = None
    #: error analysis along the operating points of a drive cycle (thesis §4.2.1)
    cycle_rms_error_pct: NonNegative | None = None
    cycle_name: str | None = None
    #: fixed motor efficiency in the constant-efficiency plant (Table 3.5, fourth column)
    constant_efficiency: Annotated[float, Field(gt=0, le=1)] | None = None

    @model_validator(mode="after")
    def _check(self) -> Efficiency:
        if self.floor_pct >= self.b0_pct:
            raise ValueError("floor_pct must be below b0_pct")
        return self


class TorqueLine(Strict):
    slope_nm_per_mps: Real
    intercept_nm: Real


class TorqueLimit(Section):
    """Torque-speed limit as the clipped upper envelope of straight lines (docs/method.md §4)."""

    torque_max_nm: Positive
    speed_max_mps: Positive
    lines: list[TorqueLine] = Field(default_factory=list)
    # written by fit-torque-limit: lines ordered by speed, where the active line changes, where
    # the envelope reaches zero, the fit's RMS torque error and standard errors
    breakpoints_mps: list[Real] | None = None
    zero_torque_speed_mps: Positive | None = None
    zero_torque_speed_stderr_mps: NonNegative | None = None
    rms_error_nm: NonNegative | None = None
    line_stderr: list[dict[str, Real]] | None = None
    measured_speed_min_mps: NonNegative | None = None
    measured_speed_max_mps: NonNegative | None = None


class ThermalStage(Strict):
    resistance_k_per_w: Positive
    capacitance_j_per_k: Positive


class Thermal(Section):
    """Foster RC network of one component (docs/method.md §5)."""

    ambient_c: Real = 25.0
    initial_c: Real | None = None
    stages: list[ThermalStage] = Field(min_length=1)
    stage_stderr: list[dict[str, Real]] | None = None
    limit_c: Real | None = None
    #: measured node this network predicts (e.g. "junction", "case"); "" for the only one
    node: str = ""
    #: derived from the stages (sum of R_i), kept for readers of the file
    total_resistance_k_per_w: Positive | None = None
    rms_error_k: NonNegative | None = None
    #: equivalent Cauer ladder from the input node (same impedance; physical node temperatures)
    cauer: list[ThermalStage] | None = None


class Pacejka(Strict):
    """Lateral magic-formula coefficients (docs/method.md §6)."""

    b: Positive
    c: Positive
    d_per_n: Positive
    e: Annotated[Real, Field(le=1)]
    camber_per_n: Real = 0.0
    nominal_load_n: Positive | None = None
    #: which axle's tyre this is ("front" / "rear"), written by fit-tyre pacejka
    axle: str | None = None
    #: B*C*D at the nominal load (N/rad) and the fit's RMS force error as a fraction of D
    cornering_stiffness_n_per_rad: Positive | None = None
    rms_error_fraction_of_d: NonNegative | None = None


class Tyre(Section):
    """Linear tyre coefficients of the lateral model and, when fitted, the magic formula."""

    front_cornering_n_per_rad: Positive
    rear_cornering_n_per_rad: Positive
    front_camber_n_per_rad: NonNegative
    rear_camber_n_per_rad: NonNegative
    pacejka: Pacejka | None = None
    pacejka_front: Pacejka | None = None
    pacejka_rear: Pacejka | None = None


class Lateral(Section):
    """Geometry and inertia of the lateral motorcycle model (docs/method.md §6, Table 3.7)."""

    lf_m: Positive
    lr_m: Positive
    yaw_inertia_kg_m2: Positive
    caster_rad: Annotated[Real, Field(ge=0, lt=1.5707963267948966)]


class Throttle(Section):
    """Throttle voltage <-> wheel speed line, with dead band and saturation (docs/method.md §7)."""

    volts_per_mps: Positive
    offset_v: Real
    dead_band_v: Real
    saturation_v: Real
    rms_error_mps: NonNegative | None = None
    speed_max_mps: Positive | None = None

    @model_validator(mode="after")
    def _check(self) -> Throttle:
        if self.dead_band_v >= self.saturation_v:
            raise ValueError(
                f"dead_band_v ({self.dead_band_v:g}) must be below saturation_v ({self.saturation_v:g})"
            )
        return self


class Controller(Section):
    """NMPC and energy-loop settings (docs/method.md §8)."""

    horizon_steps: Annotated[Whole, Field(ge=1, le=200)] = 10
    control_horizon_steps: Annotated[Whole, Field(ge=1, le=200)] = 10
    sample_time_s: Annotated[Positive, bounded(0.01, 60.0, "s", "a trip is simulated step by step at this period (shorter asks for "
                                               "memory and time without end, longer than a minute has no plant "
                                               "dynamics left to control)")] = 1.0
    beta1: NonNegative = 1.0
    beta2: NonNegative = 0.0
    beta2_min: NonNegative = 0.0
    beta2_max: NonNegative = 5.0
    energy_loop_period_s: Annotated[Positive, bounded(1.0, 1e6, "s", "the energy loop updates beta2 at this period")] = 1000.0
    #: shortest update period near the end of a trip (the loop refines when fewer than six
    #: periods of driving remain); equal to energy_loop_period_s to keep the thesis's fixed period
    energy_loop_min_period_s: Annotated[Positive, bounded(1.0, 1e6, "s", "the energy loop's shortest update period")] = 50.0
    #: extra tightening of the loop's target on over-spending (the thesis's asymmetric proportional
    #: term, doubled when measured xi > required). 0 by default: the per-road calibration already
    #: corrects the estimate by the measured/predicted energy, and the two together over-save
    #: (Table 4.10 beta2 = 0 cells +1.8 % vs +1.2 % mean surplus, docs/method.md)
    energy_loop_gain: NonNegative = 0.0
    #: the loop plans for this much more than the required distance (%), so that the noise over the
    #: last periods more often leaves energy than runs out (docs/method.md §8 "Reserve")
    energy_loop_reserve_pct: Annotated[NonNegative, bounded(0.0, 10.0, "%", "the energy loop's planned reserve")] = 0.5
    #: disturbance amplitudes of a trial (docs/method.md §8: 15 % of T_max, 5 % of v_max), which the xi
    #: estimate also expects
    torque_noise_fraction: Annotated[Real, Field(ge=0.0, le=1.0)] = 0.15
    speed_noise_fraction: Annotated[Real, Field(ge=0.0, le=1.0)] = 0.05
    #: noisy driving (s) behind each point of the xi(beta2) estimate: open-loop passes of the profile
    #: with the docs/method.md §8 disturbances (fixed seeds), energy-averaged; 0 = one noise-free pass
    xi_estimate_noise_s: Annotated[NonNegative, bounded(0.0, 1e6, "s", "noisy driving simulated behind each point of "
                                                         "the xi(beta2) estimate (more is days of work)")] = 6000.0
    style_window_s: Annotated[Positive, bounded(1.0, 1e5, "s", "the driving-style estimator's window")] = 100.0
    torque_rate_weight: NonNegative = 0.0
    torque_effort_weight: NonNegative = 1e-3
    #: the NMPC's model charges the pack's resistive losses too (``r0_ohm`` at the pack's nominal
    #: voltage), not the motor's alone as the thesis's does; off by default (docs/method.md §8
    #: "Where xi rises with beta2")
    nmpc_pack_losses: StrictBool = False

    @model_validator(mode="after")
    def _check(self) -> Controller:
        if self.beta2_min > self.beta2_max:
            raise ValueError("beta2_min must not exceed beta2_max")
        if self.control_horizon_steps > self.horizon_steps:
            raise ValueError("control_horizon_steps must not exceed horizon_steps")
        return self


class Meta(Strict):
    schema_version: Whole = SCHEMA_VERSION

    @field_validator("schema_version")
    @classmethod
    def _known_version(cls, value: int) -> int:
        if value not in SCHEMA_VERSIONS:
            raise _refuse(f"schema version {value} is not one this ecobench reads "
                             f"(it reads {', '.join(str(v) for v in SCHEMA_VERSIONS)}); a newer ecobench wrote it?")
        return value
    name: str = ""
    description: str = ""
    preset: str | None = None


class ParameterSet(Strict):
    """The whole parameter-set file. Every table is optional; commands say which they need."""

    meta: Meta = Field(default_factory=Meta)
    vehicle: Vehicle | None = None
    battery: Battery | None = None
    inverter: Inverter | None = None
    efficiency: Efficiency | None = None
    torque_limit: TorqueLimit | None = None
    thermal: dict[str, Thermal] = Field(default_factory=dict)
    tyre: Tyre | None = None
    lateral: Lateral | None = None
    throttle: Throttle | None = None
    controller: Controller | None = None

    @field_validator("thermal")
    @classmethod
    def _names(cls, value: dict[str, Thermal]) -> dict[str, Thermal]:
        for name in value:
            if not name.replace("_", "").replace("-", "").isalnum():
                raise ValueError(f"thermal component name '{name}' must be letters, digits, '_' or '-'")
        return value

    def require(self, *sections: str) -> None:
        """Refuse a parameter set that lacks a table a command needs."""
        from ecobench.errors import InputError

        missing = [s for s in sections if not getattr(self, s, None)]
        if missing:
            raise InputError(
                "parameter set lacks table(s) " + ", ".join(f"[{m}]" for m in missing)
                + " (start from a preset: see `ecobench params preset` and its list)"
            )

    def to_toml_dict(self) -> dict[str, Any]:
        """Plain dict for TOML: ``None`` values and empty tables are left out."""
        return _drop_empty(self.model_dump(mode="json", exclude_none=True))


def _drop_empty(value: Any) -> Any:
    if isinstance(value, dict):
        out = {k: _drop_empty(v) for k, v in value.items()}
        return {k: v for k, v in out.items() if v != {} and v is not None}
    if isinstance(value, list):
        return [_drop_empty(v) for v in value]
    return value


SECTION_NAMES = tuple(n for n in ParameterSet.model_fields if n != "meta")


def controller_section(params: ParameterSet) -> Controller:
    """The ``[controller]`` table, or its defaults."""
    return params.controller or Controller()


def speed_limit_mps(params: ParameterSet) -> float:
    """The fastest the vehicle can go: ``[vehicle] speed_max_mps`` and ``[torque_limit] speed_max_mps``."""
    v_max = float(params.vehicle.speed_max_mps)
    if params.torque_limit is not None:
        v_max = min(v_max, float(params.torque_limit.speed_max_mps))
    return v_max
