"""Pydantic schema of the parameter-set file (SPEC §11).

Keys carry their units (``mass_kg``, ``tau_s``); values are SI except where the unit in the name
says otherwise (the efficiency paraboloid is in rpm and Nm, as the thesis publishes it). Unknown
keys, wrong types and out-of-range values are refused when the file is read, with the key's path.
The key names are a public contract: add keys freely, rename none without a migration.

Each section may carry ``provenance`` (written by the fit command that produced it) and
``sources`` (key -> citation, used by the presets to say where every number came from).
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

SCHEMA_VERSION = 1

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(ge=0, le=1)]


class Strict(BaseModel):
    """Base of every table: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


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

    x: list[float] = Field(min_length=2)
    y: list[float] = Field(min_length=2)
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
    """Longitudinal vehicle model (SPEC §1)."""

    name: str = ""
    mass_kg: Positive
    frontal_area_m2: Positive
    drag_coefficient: Positive
    air_density_kg_m3: Positive
    wheel_radius_m: Positive
    rolling_mu0: NonNegative
    rolling_mu1_s2_per_m2: NonNegative = 0.0
    gravity_mps2: Positive = 9.81
    torque_min_nm: Annotated[float, Field(le=0)]
    torque_max_nm: Positive
    speed_min_mps: NonNegative = 0.0
    speed_max_mps: Positive
    wind_speed_mps: float = 0.0
    wind_angle_rad: float = 0.0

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
    """Thevenin battery pack model with one RC pair (SPEC §2)."""

    voltage_nominal_v: Positive
    capacity_ah: Positive
    r0_ohm: NonNegative
    r1_ohm: NonNegative
    c1_f: Positive
    ocv_table: OcvTable | None = None
    cell: str = ""
    cells_series: Annotated[int, Field(ge=1)] | None = None
    cells_parallel: Annotated[int, Field(ge=1)] | None = None
    soc_min: Fraction = 0.0
    current_max_a: Positive | None = None
    temperature_c: float = 25.0
    #: multiplier of r0 (and r1) versus cell temperature, 1.0 at 25 C (Table 3.4)
    resistance_factor_table: LookupTable | None = None
    #: multiplier of the capacity versus cell temperature, 1.0 at 25 C (Table 3.4)
    capacity_factor_table: LookupTable | None = None
    #: fixed efficiency of the pack in the constant-efficiency plant (Table 3.5, fourth column)
    constant_efficiency: Annotated[float, Field(gt=0, le=1)] | None = None
    #: true: the capacity factor follows the pack temperature during a trip (else: taken at the start)
    capacity_follows_temperature: bool | None = None


class Inverter(Section):
    """Three-phase MOSFET inverter losses (SPEC §2, thesis §3.2.2)."""

    device: str = ""
    devices: Annotated[int, Field(ge=1)] = 6
    rds_on_ohm: NonNegative
    switching_frequency_hz: NonNegative
    switching_energy_on_j: NonNegative = 0.0
    switching_energy_off_j: NonNegative = 0.0
    diode_voltage_v: NonNegative = 0.0
    diode_resistance_ohm: NonNegative = 0.0
    temperature_c: float = 25.0
    #: R_ds_on in ohm versus junction temperature (Table 3.4)
    rds_on_table: LookupTable | None = None
    #: fixed efficiency of the inverter in the constant-efficiency plant (Table 3.5, fourth column)
    constant_efficiency: Annotated[float, Field(gt=0, le=1)] | None = None


class Efficiency(Section):
    """Paraboloid motor efficiency model eta = B0 - B1 (n - n_c)^2 - B2 (T - T_c)^2 (SPEC §3)."""

    b0_pct: Annotated[float, Field(gt=0, le=100)]
    b1_per_rpm2: NonNegative
    b2_per_nm2: NonNegative
    speed_center_rpm: float
    torque_center_nm: float
    floor_pct: Annotated[float, Field(ge=0, lt=100)] = 5.0
    rms_error_pct: NonNegative | None = None
    b0_pct_stderr: NonNegative | None = None
    b1_per_rpm2_stderr: NonNegative | None = None
    b2_per_nm2_stderr: NonNegative | None = None
    speed_center_rpm_stderr: NonNegative | None = None
    torque_center_nm_stderr: NonNegative | None = None
    #: parameter correlation matrix in the order b0, b1, b2, speed_center, torque_center
    correlation: list[list[float]] | None = None
    region: str = "motoring"
    #: how the paraboloid was fitted: "nonlinear" (all five parameters) or "centroid" (thesis)
    method: str = "nonlinear"
    #: number of map points the fit used
    n_points: Annotated[int, Field(ge=0)] | None = None
    #: error analysis (surface - map, percentage points) over every map point of the region
    mean_error_pct: float | None = None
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
    slope_nm_per_mps: float
    intercept_nm: float


class TorqueLimit(Section):
    """Torque-speed limit as the clipped upper envelope of straight lines (SPEC §4)."""

    torque_max_nm: Positive
    speed_max_mps: Positive
    lines: list[TorqueLine] = Field(default_factory=list)
    # written by fit-torque-limit: lines ordered by speed, where the active line changes, where
    # the envelope reaches zero, the fit's RMS torque error and standard errors
    breakpoints_mps: list[float] | None = None
    zero_torque_speed_mps: Positive | None = None
    zero_torque_speed_stderr_mps: NonNegative | None = None
    rms_error_nm: NonNegative | None = None
    line_stderr: list[dict[str, float]] | None = None
    measured_speed_min_mps: NonNegative | None = None
    measured_speed_max_mps: NonNegative | None = None


class ThermalStage(Strict):
    resistance_k_per_w: Positive
    capacitance_j_per_k: Positive


class Thermal(Section):
    """Foster RC network of one component (SPEC §5)."""

    ambient_c: float = 25.0
    initial_c: float | None = None
    stages: list[ThermalStage] = Field(min_length=1)
    stage_stderr: list[dict[str, float]] | None = None
    limit_c: float | None = None
    #: measured node this network predicts (e.g. "junction", "case"); "" for the only one
    node: str = ""
    #: derived from the stages (sum of R_i), kept for readers of the file
    total_resistance_k_per_w: Positive | None = None
    rms_error_k: NonNegative | None = None
    #: equivalent Cauer ladder from the input node (same impedance; physical node temperatures)
    cauer: list[ThermalStage] | None = None


class Pacejka(Strict):
    """Lateral magic-formula coefficients (SPEC §6)."""

    b: Positive
    c: Positive
    d_per_n: Positive
    e: Annotated[float, Field(le=1)]
    camber_per_n: float = 0.0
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
    """Geometry and inertia of the lateral motorcycle model (SPEC §6, Table 3.7)."""

    lf_m: Positive
    lr_m: Positive
    yaw_inertia_kg_m2: Positive
    caster_rad: Annotated[float, Field(ge=0, lt=1.5707963267948966)]


class Throttle(Section):
    """Throttle voltage <-> wheel speed line, with dead band and saturation (SPEC §7)."""

    volts_per_mps: Positive
    offset_v: float
    dead_band_v: float
    saturation_v: float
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
    """NMPC and energy-loop settings (SPEC §8)."""

    horizon_steps: Annotated[int, Field(ge=1, le=200)] = 10
    control_horizon_steps: Annotated[int, Field(ge=1, le=200)] = 10
    sample_time_s: Positive = 1.0
    beta1: NonNegative = 1.0
    beta2: NonNegative = 0.0
    beta2_min: NonNegative = 0.0
    beta2_max: NonNegative = 5.0
    energy_loop_period_s: Positive = 1000.0
    #: shortest update period near the end of a trip (the loop refines when fewer than three
    #: periods of driving remain); equal to energy_loop_period_s to keep the thesis's fixed period
    energy_loop_min_period_s: Positive = 100.0
    #: extra tightening of the loop's target on over-spending (the thesis's asymmetric proportional
    #: term, doubled when measured xi > required). 0 by default: the per-road calibration already
    #: corrects the estimate by the measured/predicted energy, and the two together over-save
    #: (Table 4.10 beta2 = 0 cells +1.8 % vs +1.2 % mean surplus, docs/method.md)
    energy_loop_gain: NonNegative = 0.0
    #: disturbance amplitudes of a trial (SPEC §8: 15 % of T_max, 5 % of v_max), which the xi
    #: estimate also expects
    torque_noise_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.15
    speed_noise_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05
    #: noisy driving (s) behind each point of the xi(beta2) estimate: open-loop passes of the profile
    #: with the SPEC §8 disturbances (fixed seeds), energy-averaged; 0 = one noise-free pass
    xi_estimate_noise_s: NonNegative = 6000.0
    style_window_s: Positive = 100.0
    torque_rate_weight: NonNegative = 0.0
    torque_effort_weight: NonNegative = 1e-3

    @model_validator(mode="after")
    def _check(self) -> Controller:
        if self.beta2_min > self.beta2_max:
            raise ValueError("beta2_min must not exceed beta2_max")
        if self.control_horizon_steps > self.horizon_steps:
            raise ValueError("control_horizon_steps must not exceed horizon_steps")
        return self


class Meta(Strict):
    schema_version: int = SCHEMA_VERSION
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
