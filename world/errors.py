"""The errors of real robots: the scenario's `[errors]` section, one frozen dataclass with each setting's unit and
source beside it.

Every setting is 0 (or off) by default, so a profile that sets none of them (`ideal`, `lifelike`) runs on the
same floats as before the section existed. The `field` profile (world/params.py) sets them to the magnitudes of
a Pioneer 2-DX with a SICK LMS200 on a campus Wi-Fi; docs/field.md lists them with their sources. Where a
source is memory or judgment rather than a document read, the docs say "unverified".

Every random draw is keyed by (seed, robot, tick, purpose) (`fallin.world.keyed_noise.keyed`), so a lockstep run of
processes still equals `fallin sim` float for float. world/field.py applies the errors to the world's phases;
world/delivery.py applies the realtime ones (latency, jitter, dropped observations) to the server's sends.
"""

from __future__ import annotations

from dataclasses import dataclass

from fallin.agents import settings
from fallin.agents.settings import setting

LOCALIZATIONS = ("gps", "odom")
MAX_DELAY = 10.0
"""Longest median observation delay (s) a scenario may ask for."""
MAX_JITTER = 4.0
"""Largest sigma of the logarithm of the observation delay."""
PROBABILITY = {"low": 0, "high": 1, "open_high": True}
"""A probability per draw, below 1 (the declaration of agents/settings.py)."""
FRACTION = PROBABILITY
"""A fraction of a speed, a distance or a time, below 1."""


@dataclass(frozen=True)
class ErrorParams:
    """The error models of one run (units and sources beside each field; docs/field.md)."""

    # Actuation: the body moves at command x (1 + scale) x (1 + slip).
    speed_scale: float = setting(0.0, **FRACTION)
    """Per-robot scale error on linear speed, drawn once, uniform in +-speed_scale (fraction). Unverified:
    judgment after Borenstein & Feng 1996 (unequal wheel diameters dominate; their figures not read)."""
    turn_scale: float = setting(0.0, **FRACTION)
    """Per-robot scale error on turn rate, drawn once, uniform in +-turn_scale (fraction). Unverified: judgment
    after Borenstein & Feng 1996 (an uncertain effective wheelbase)."""
    speed_slip: float = setting(0.0, low=0)
    """Per-tick slip on linear speed, Gaussian with this sigma (fraction of the speed). Unverified: judgment."""
    turn_slip: float = setting(0.0, low=0)
    """Per-tick slip on turn rate, Gaussian with this sigma (fraction of the turn rate). Unverified: judgment."""

    # Localization and odometry: one dead-reckoned estimate per robot (world/field.py).
    localization: str = setting("gps", choices=LOCALIZATIONS)
    """"gps": the observation's y and heading are the truth; "odom": they are the odometry's estimate (Stage's
    position model, libstage/model_position.cc)."""
    odometry: bool = setting(True)
    """Whether the base reports its wheel odometry in the observation (`Observation.odometry`)."""
    odom_error_x: float = setting(0.0, **FRACTION)
    """Per-robot scale error on the distance the odometry counts forward, drawn once, uniform in
    +-odom_error_x / 2 (a span, as Stage's `odom_error`; Stage's default 0.03, model_position.cc:108)."""
    odom_error_y: float = setting(0.0, **FRACTION)
    """The same on sideways distance (span; Stage's default 0.03, model_position.cc:109)."""
    odom_error_heading: float = setting(0.0, **FRACTION)
    """The same on the angle the odometry counts turned (span; Stage's default 0.05, model_position.cc:111)."""
    odom_noise_linear: float = setting(0.0, low=0)
    """Per-tick Gaussian error on the distance counted, sigma as a fraction of it (Stage has none).
    Unverified: judgment, Borenstein's non-systematic errors."""
    odom_noise_angular: float = setting(0.0, low=0)
    """Per-tick Gaussian error on the angle counted, sigma as a fraction of it. Unverified: judgment."""

    # Laser: a return reads r + bias + N(0, sigma^2); a dropout reads no return (null, as beyond range_max).
    laser_sigma: float = setting(0.0, low=0)
    """Gaussian range noise on each return (m). Unverified: the SICK LMS200's statistical error, 1 sigma 5 mm
    (mm mode, up to 8 m) from its Technical Description, not read; SICK's LMS5xx states 6 mm."""
    laser_bias: float = setting(0.0, low=0)
    """Per-robot range offset, drawn once, uniform in +-laser_bias (m). Unverified: the LMS200's systematic
    error, +-15 mm (mm mode, 1-8 m)."""
    laser_dropout: float = setting(0.0, **PROBABILITY)
    """Probability that a beam with a return reads none instead (per beam per tick). Unverified: judgment."""

    # Fiducials: Table 1's noise is the sensors' (sensors.range_noise, sensors.bearing_noise).
    fiducial_miss: float = setting(0.0, **PROBABILITY)
    """Probability that a reading the finder would take is missing (per reading per tick). Unverified:
    judgment; Stage never misses, and no source gives a per-frame miss rate."""

    # Clocks: the time a robot sees is t (1 + drift) + offset, in every clock mode.
    clock_offset: float = setting(0.0, low=0)
    """Sigma of each robot's clock offset (s), Gaussian, drawn once and clipped to +-4 sigma. NTP on a LAN
    keeps clocks within 1 ms (RFC 5905 practice; secondary sources)."""
    clock_drift: float = setting(0.0, **FRACTION)
    """Per-robot clock rate error, drawn once, uniform in +-clock_drift (s/s). The CTS TF20 32.768 kHz
    crystal's standard tolerance is +-20 ppm at 25 C (its data sheet)."""

    # Realtime delivery of observations (world/delivery.py; the lockstep clock waits for every robot instead).
    obs_latency: float = setting(0.0, low=0, high=MAX_DELAY)
    """Median one-way delay of an observation (s); the delay is lognormal. Sui et al., MobiSys 2016: a Wi-Fi
    hop's round trip has a median of about 3 ms, so one way about 1.5 ms."""
    obs_jitter: float = setting(0.0, low=0, high=MAX_JITTER)
    """Sigma of the logarithm of that delay. 1.48 puts the 90th percentile at 6.6 x the median (Sui et al.:
    about 20 ms round trip against 3 ms)."""
    obs_drop: float = setting(0.0, **PROBABILITY)
    """Probability that an observation is never delivered (per robot per tick). Unverified: judgment; 802.11
    retries unicast frames, and no source gives one figure for residual loss."""

    def __post_init__(self) -> None:
        problems = problems_of(self)
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def any(self) -> bool:
        """Whether any error is on (the odometry alone changes no float of the run)."""
        return self != ErrorParams(odometry=self.odometry)


def problems_of(errors: ErrorParams) -> list[str]:
    """Every setting out of its declared range (agents/settings.py), then the one rule between settings, in the
    loader's words (an empty list when all are valid)."""
    problems = settings.problems("errors", errors)
    if not problems and errors.localization == "odom" and not errors.odometry:
        problems.append("errors.localization 'odom' needs errors.odometry = true (it is the odometry's estimate)")
    return problems


def field_errors() -> ErrorParams:
    """The `field` profile's errors (docs/field.md gives each one's source)."""
    return ErrorParams(
        speed_scale=0.01,
        turn_scale=0.02,
        speed_slip=0.01,
        turn_slip=0.02,
        localization="odom",
        odom_error_x=0.03,
        odom_error_y=0.03,
        odom_error_heading=0.05,
        odom_noise_linear=0.01,
        odom_noise_angular=0.02,
        laser_sigma=0.005,
        laser_bias=0.015,
        laser_dropout=0.01,
        fiducial_miss=0.02,
        clock_offset=0.0005,
        clock_drift=20e-6,
        obs_latency=0.0015,
        obs_jitter=1.48,
        obs_drop=0.01,
    )
