"""The one configuration file (docs/configuration.md): robot, rings, filter, ranging, zones.

The file is TOML; angles are given in degrees there (``*_deg``) and held in
radians here (``*_rad``). Loading is done by :func:`load_config` alone, which
validates every key and raises :class:`~circumsense.errors.ConfigError` with a
one-line message naming the file, the key, the value and what was expected.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from circumsense.errors import ConfigError, read_user_file

DEFAULT_CONFIG_NAME = "default.toml"


@dataclass(frozen=True)
class SegmentConfig:
    """One PCC segment (docs/design.md, "Kinematics")."""

    name: str = "seg0"
    length_mm: float = 60.0
    cable_radius_mm: float = 3.2
    n_cables: int = 3
    n_disks: int = 10
    first_cable_azimuth_rad: float = 0.0
    cable_numbering: str = "clockwise"  # "clockwise" (eq. 4) or "counterclockwise"
    cable_model: str = "arc"  # "arc" or "chord"


@dataclass(frozen=True)
class RingConfig:
    """One sensing ring on one disk (docs/design.md, "Ring geometry")."""

    name: str = "ring0"
    segment: int = 0
    disk: int = 5
    n_units: int = 4
    sleeve_diameter_mm: float = 11.0
    unit_spacing_mm: float = 5.76
    first_azimuth_rad: float = -math.pi / 2
    axial_offset_mm: float = 0.0
    #: Distance from each sensor's face to the surface its gap is measured from (a sleeve or window
    #: in front of the face), mm. At or beyond the sensor's peak distance the near branch of its
    #: response (the reading falling again toward contact) cannot be reached.
    optical_offset_mm: float = 0.0
    channels: tuple[int, ...] = (0, 1, 2, 3)
    calibration: Path | None = None

    @property
    def unit_pitch_rad(self) -> float:
        """Δα = 2 L_s / D_o (docs/design.md, "Ring geometry"; the paper's ϑ_s is this over 2π)."""
        return 2.0 * self.unit_spacing_mm / self.sleeve_diameter_mm

    def unit_names(self) -> list[str]:
        return [f"{self.name}/u{i}" for i in range(self.n_units)]


@dataclass(frozen=True)
class FilterConfig:
    """Streaming preprocessing (docs/filtering.md)."""

    order: str = "reject_first"
    ma_window: int = 10
    iqr_window: int = 20
    iqr_k: float = 1.5
    iqr_floor_counts: float = 2.0
    fast_window: int = 5  #: samples of the running median feeding the fast zone path (docs/latency.md)


@dataclass(frozen=True)
class RangingConfig:
    max_distance_mm: float = 5.0


@dataclass(frozen=True)
class ZoneConfig:
    intrusion_mm: float = 1.0
    warning_mm: float = 2.0
    stale_s: float = 0.05
    max_age_s: float = 2.0
    hysteresis_mm: float = 0.1  #: a zone is left only once the gap exceeds its threshold by this much
    release_samples: int = 3  #: ... for this many consecutive samples (minimum dwell on the way out)
    #: The fastest the tissue and a unit may close on each other that the zones must keep up with, mm/s:
    #: the thresholds are entered this speed x the fast path's lag early (0: at the thresholds).
    max_approach_mm_s: float = 0.0

    def lead_mm(self, fast_window: int, rate_hz: float) -> float:
        """How far before each threshold a zone is entered, mm: ``max_approach_mm_s`` times the lag of
        the fast path's running median on an approach, ``(fast_window - 1) / 2`` frames."""
        return self.max_approach_mm_s * 0.5 * (fast_window - 1) / rate_hz


@dataclass(frozen=True)
class TissueConfig:
    """How unlike the calibration target the tissue may be (docs/design.md, "Tissue").

    A reading is taken to be ``floor + s (V_cal(d) - floor)`` with ``V_cal`` the calibrated curve
    and the scale ``s`` anywhere in ``[s_min, s_max]``: the reflectance relative to the target
    times the tilt's factor ``cos(tilt) ** tilt_exponent``. Each unit's gap is then an interval
    (``MapUpdate.gap_min_mm`` .. ``gap_max_mm``) and the zones are decided from its near end.
    """

    reflectance_min_rel: float = 0.2 / 0.35  #: the darkest tissue, relative to the calibration target (albedo 0.2)
    reflectance_max_rel: float = 0.6 / 0.35  #: the brightest (albedo 0.6 against the 0.35 target)
    max_tilt_deg: float = 45.0  #: the largest tilt of the surface from normal incidence
    tilt_exponent: float = 1.35  #: the signal falls as cos(tilt) ** this (0.63 at 45 deg)

    @property
    def scale_min(self) -> float:
        """``s_min``: the dimmest reading relative to the calibration target's (darkest, most tilted)."""
        return self.reflectance_min_rel * math.cos(math.radians(self.max_tilt_deg)) ** self.tilt_exponent

    @property
    def scale_max(self) -> float:
        """``s_max``: the brightest (a tilt only dims)."""
        return self.reflectance_max_rel


@dataclass(frozen=True)
class HealthConfig:
    """Sensor and link health checks (docs/latency.md); any failed check makes a unit ``UNKNOWN``."""

    enabled: bool = True
    rail_low_counts: float = 0.0  #: a reading <= this is at the low rail (disconnected input, dead unit)
    rail_high_counts: float = 1023.0  #: a reading >= this is at the high rail (saturated ADC)
    rail_samples: int = 3  #: consecutive samples at the low rail before the unit is flagged
    rail_high_samples: int = 1  #: ... at the high rail (above the output's cap: never a healthy reading)
    stuck_samples: int = 20  #: consecutive bit-identical readings before the unit is flagged stuck
    band_margin_frac: float = 0.25  #: beyond the calibrated peak / below the dark level by this share of the band
    jump_counts: float = 60.0  #: a sample-to-sample change this large ...
    jump_min_units: int = 3  #: ... on this many units of one ring at once, same sign, is an ambient/supply jump
    jump_hold_s: float = 1.0  #: longest a jump keeps its units unknown unless readings return to the old level
    max_frames_lost: int = 0  #: a sequence gap losing more frames than this flags the link
    link_recover_frames: int = 5  #: consecutive good frames after a link fault before trusting it again
    probe_max_counts: float = 450.0  #: the pull-up probe is conclusive at readings up to this (shift >= ~10 counts)
    probe_silent_counts: float = 4.0  #: |probe - reading| <= this: the probe went unanswered (a live input: >= ~10)
    probe_frames: int = 3  #: unanswered in this many of the last probe_window frames flags the unit ...
    probe_window: int = 5  #: ... (a median of 5: spikes cannot do it; a frozen unit is flagged on its first frame)
    probe_open_frac: float = 0.25  #: the probe lifts the input this share of the way to full scale: open input
    led_min_counts: float = 35.0  #: an LED current below this (wire protocol v3) is a dead or open LED or wire ...
    led_max_counts: float = 75.0  #: ... and above this a shorted one (healthy: 55-62 counts through 100 Ohm)
    dark_max_counts: float = 300.0  #: a reading with the LED off at or above this: ambient light or an input stuck
    dark_shift_max_counts: float = 8.0  #: the LED-off level moved off its reference by more (ring-relative): stuck ...
    dark_shift_frames: int = 2  #: ... for this many frames in a row (a spike is one frame)
    #: the light's change in the 107 µs from a unit's dark to its probe conversion (both LED off: the probe's
    #: shift off its own reference) beyond this on the ring's second-most-moved unit, dark_shift_frames
    #: frames in a row: a flicker lit - dark cannot cancel, every unit of the ring unknown ...
    flicker_max_counts: float = 6.0
    flicker_hold_s: float = 2.0  #: ... until it has been below for this long (a slow beat dips below for a while)
    fingerprint_check: bool = True  #: at start, each unit's LED current against its calibration's fingerprint
    fingerprint_frames: int = 16  #: frames averaged for that check (the units are unknown until it is done)
    fingerprint_tolerance_frac: float = 0.01  #: a unit's ring-relative LED current off by more: not the unit
    drift_max_frac: float = 0.35  #: LED current off its reference by more: unknown (within: rescaled)
    drift_smoothing_frames: int = 8  #: time constant of the LED current's running mean, frames
    #: one LED line (sampling.led_line = "shared"): its current's running mean off its reference by more:
    #: every unit unknown (an LED shorted or weakened, or the supply moved: the line cannot tell which)
    led_line_tolerance_frac: float = 0.03
    #: an LED's current risen past its reference by more: unknown (a shorted LED draws ~1.3x and gives no light)
    led_rise_max_frac: float = 0.15


@dataclass(frozen=True)
class Config:
    """The whole configuration, built by :func:`load_config`."""

    segments: tuple[SegmentConfig, ...] = (SegmentConfig(),)
    rings: tuple[RingConfig, ...] = (RingConfig(),)
    filter: FilterConfig = field(default_factory=FilterConfig)
    ranging: RangingConfig = field(default_factory=RangingConfig)
    zones: ZoneConfig = field(default_factory=ZoneConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    tissue: TissueConfig = field(default_factory=TissueConfig)
    rate_hz: float = 100.0
    #: How the firmware lights the LEDs (wire protocol v3): ``"per_unit"`` (``make``: one pin per LED,
    #: one LED lit at a time, one current conversion each) or ``"shared"`` (``make LED_SHARED=1``: one
    #: line for every LED, all lit together, one current conversion for the line in every unit's field).
    led_line: str = "per_unit"
    source: str = "<defaults>"

    @property
    def n_units(self) -> int:
        return sum(r.n_units for r in self.rings)

    @property
    def n_channels(self) -> int:
        """Channels a frame must carry: one past the highest channel any unit reads."""
        return 1 + max(c for r in self.rings for c in r.channels)

    @property
    def n_cables_total(self) -> int:
        return sum(s.n_cables for s in self.segments)

    @property
    def unit_channels(self) -> tuple[int, ...]:
        """Channel read by each unit, units in ring order."""
        return tuple(c for r in self.rings for c in r.channels)

    def unit_names(self) -> list[str]:
        return [n for r in self.rings for n in r.unit_names()]

    def with_overrides(self, **changes: Any) -> Config:
        return replace(self, **changes)


#: The firmware's LED wirings (``Config.led_line``).
LED_LINES = ("per_unit", "shared")
#: Most channels a configuration may read (every ring together): 64 rings x 64 units. The wire protocol
#: carries at most 26 channels a frame; larger rings come through other links (the API, recordings).
MAX_CHANNELS = 4096
#: Largest segment length and cable radius a configuration may state, mm: a 10 m robot, a 1 m cable
#: circle. Beyond them the kinematics' floating point no longer resolves a sub-millimetre gap.
MAX_SEGMENT_LENGTH_MM = 10_000.0
MAX_CABLE_RADIUS_MM = 1_000.0


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, so an error line stays one short line."""
    text = repr(value)
    if len(text) <= limit:
        return text
    if isinstance(value, list | tuple):
        return f"{text[:limit - 20]}... ({len(value)} items)"
    return f"{text[:limit]}..."


class _Reader:
    """Typed access to a TOML table, with errors that name file and key."""

    def __init__(self, file: str, table: dict[str, Any], prefix: str) -> None:
        self.file = file
        self.table = table
        self.prefix = prefix
        self.used: set[str] = set()

    def _fail(self, key: str, value: Any, expected: str) -> ConfigError:
        return ConfigError(f"{self.file}: {self.prefix}{key} = {short_repr(value)}: expected {expected}")

    def number(self, key: str, default: float, *, minimum: float | None = None,
               strict_min: bool = False, maximum: float | None = None) -> float:
        self.used.add(key)
        value = self.table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self._fail(key, value, "a finite number")
        if minimum is not None and (value < minimum or (strict_min and value == minimum)):
            raise self._fail(key, value, f"a number {'>' if strict_min else '>='} {minimum}")
        if maximum is not None and value > maximum:
            raise self._fail(key, value, f"a number <= {maximum}")
        return float(value)

    def angle_rad(self, stem: str, default_deg: float) -> float:
        """An angle given as ``<stem>_deg`` (the user's form) or ``<stem>_rad`` (exact, as recordings
        store it), in radians; both at once is an error."""
        deg, rad = f"{stem}_deg", f"{stem}_rad"
        if deg in self.table and rad in self.table:
            raise ConfigError(f"{self.file}: {self.prefix}{deg} and {self.prefix}{rad}: expected one of the two")
        if rad in self.table:
            return self.number(rad, 0.0, minimum=-4 * math.pi, maximum=4 * math.pi)
        self.used.add(rad)
        return math.radians(self.number(deg, default_deg, minimum=-720.0, maximum=720.0))

    def integer(self, key: str, default: int, *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        self.used.add(key)
        value = self.table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self._fail(key, value, "an integer")
        if minimum is not None and value < minimum:
            raise self._fail(key, value, f"an integer >= {minimum}")
        if maximum is not None and value > maximum:
            raise self._fail(key, value, f"an integer <= {maximum}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        self.used.add(key)
        value = self.table.get(key, default)
        if not isinstance(value, bool):
            raise self._fail(key, value, "true or false")
        return value

    def choice(self, key: str, default: str, choices: tuple[str, ...]) -> str:
        self.used.add(key)
        value = self.table.get(key, default)
        if value not in choices:
            raise self._fail(key, value, "one of " + ", ".join(f'"{c}"' for c in choices))
        return str(value)

    def string(self, key: str, default: str) -> str:
        self.used.add(key)
        value = self.table.get(key, default)
        if not isinstance(value, str):
            raise self._fail(key, value, "a string")
        return value

    def int_list(self, key: str, default: list[int]) -> tuple[int, ...]:
        self.used.add(key)
        value = self.table.get(key, default)
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v < MAX_CHANNELS for v in value
        ):
            raise self._fail(key, value, f"a list of channel indices (integers 0..{MAX_CHANNELS - 1})")
        return tuple(value)

    def check_unknown(self) -> None:
        for key in self.table:
            if key not in self.used:
                known = ", ".join(sorted(self.used))
                raise ConfigError(f"{self.file}: {self.prefix}{key}: unknown key (known here: {known})")


def _table(file: str, doc: dict[str, Any], key: str) -> dict[str, Any]:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{file}: [{key}] = {short_repr(value)}: expected a table")
    return value


def _array_of_tables(file: str, doc: dict[str, Any], key: str) -> list[dict[str, Any]]:
    value = doc.get(key)
    if value is None:
        return [{}]
    if not isinstance(value, list) or not value or not all(isinstance(v, dict) for v in value):
        raise ConfigError(f"{file}: [[{key}]]: expected one or more [[{key}]] tables")
    return value


def config_from_dict(doc: dict[str, Any], file: str = "<dict>", base_dir: Path | None = None) -> Config:
    """Build and validate a :class:`Config` from a parsed TOML document."""
    known_top = {"sampling", "segments", "rings", "filter", "ranging", "zones", "health", "tissue"}
    for key in doc:
        if key not in known_top:
            raise ConfigError(f"{file}: {key}: unknown section (expected one of {', '.join(sorted(known_top))})")

    sampling = _Reader(file, _table(file, doc, "sampling"), "sampling.")
    rate_hz = sampling.number("rate_hz", 100.0, minimum=0.0, strict_min=True, maximum=100_000.0)
    led_line = sampling.choice("led_line", "per_unit", LED_LINES)
    sampling.check_unknown()

    segments = []
    for i, table in enumerate(_array_of_tables(file, doc, "segments")):
        r = _Reader(file, table, f"segments[{i}].")
        d = SegmentConfig()
        segments.append(SegmentConfig(
            name=r.string("name", f"seg{i}"),
            length_mm=r.number("length_mm", d.length_mm, minimum=0.0, strict_min=True,
                               maximum=MAX_SEGMENT_LENGTH_MM),
            cable_radius_mm=r.number("cable_radius_mm", d.cable_radius_mm, minimum=0.0, strict_min=True,
                                     maximum=MAX_CABLE_RADIUS_MM),
            n_cables=r.integer("n_cables", d.n_cables, minimum=3, maximum=64),
            n_disks=r.integer("n_disks", d.n_disks, minimum=1, maximum=10_000),
            first_cable_azimuth_rad=r.angle_rad("first_cable_azimuth", 0.0),
            cable_numbering=r.choice("cable_numbering", d.cable_numbering, ("clockwise", "counterclockwise")),
            cable_model=r.choice("cable_model", d.cable_model, ("arc", "chord")),
        ))
        r.check_unknown()

    rings: list[RingConfig] = []
    for i, table in enumerate(_array_of_tables(file, doc, "rings")):
        r = _Reader(file, table, f"rings[{i}].")
        rd = RingConfig()
        segment = r.integer("segment", 0, minimum=0, maximum=len(segments) - 1)
        n_units = r.integer("n_units", rd.n_units, minimum=1, maximum=MAX_CHANNELS)
        default_channels = list(range(sum(x.n_units for x in rings), sum(x.n_units for x in rings) + n_units))
        channels = r.int_list("channels", default_channels)
        if len(channels) != n_units:
            raise ConfigError(f"{file}: rings[{i}].channels = {short_repr(list(channels))}: expected {n_units} "
                              f"channel indices, one per unit (n_units = {n_units})")
        calib = r.string("calibration", "")
        calib_path = None
        if calib:
            calib_path = Path(calib)
            if not calib_path.is_absolute() and base_dir is not None:
                calib_path = base_dir / calib_path
        ring = RingConfig(
            name=r.string("name", f"ring{i}"),
            segment=segment,
            disk=r.integer("disk", rd.disk, minimum=1, maximum=segments[segment].n_disks),
            n_units=n_units,
            sleeve_diameter_mm=r.number("sleeve_diameter_mm", rd.sleeve_diameter_mm, minimum=0.0,
                                        strict_min=True),
            unit_spacing_mm=r.number("unit_spacing_mm", rd.unit_spacing_mm, minimum=0.0, strict_min=True),
            first_azimuth_rad=r.angle_rad("first_azimuth", -90.0),
            axial_offset_mm=r.number("axial_offset_mm", 0.0),
            optical_offset_mm=r.number("optical_offset_mm", rd.optical_offset_mm, minimum=0.0, maximum=10.0),
            channels=channels,
            calibration=calib_path,
        )
        if ring.unit_pitch_rad * (n_units - 1) >= 2 * math.pi:
            raise ConfigError(f"{file}: rings[{i}].unit_spacing_mm = {ring.unit_spacing_mm}: the "
                              f"{n_units} units would wrap past a full turn of the "
                              f"{ring.sleeve_diameter_mm} mm sleeve; expected "
                              f"< {math.pi * ring.sleeve_diameter_mm / max(n_units - 1, 1):.3g} mm")
        r.check_unknown()
        rings.append(ring)
    all_channels = [c for ring in rings for c in ring.channels]
    if len(all_channels) > MAX_CHANNELS:
        raise ConfigError(f"{file}: rings[*].n_units: {len(all_channels)} units in all: expected at most "
                          f"{MAX_CHANNELS}")
    if len(set(all_channels)) != len(all_channels):
        seen: set[int] = set()
        dup = next(c for c in all_channels if c in seen or seen.add(c))  # type: ignore[func-returns-value]
        raise ConfigError(f"{file}: rings[*].channels: channel {dup} is read by more than one unit: expected "
                          "each channel to be read by one unit only")
    names = [ring.name for ring in rings]
    if len(set(names)) != len(names):
        raise ConfigError(f"{file}: rings[*].name = {short_repr(names)}: expected distinct ring names")

    fr = _Reader(file, _table(file, doc, "filter"), "filter.")
    fd = FilterConfig()
    filt = FilterConfig(
        order=fr.choice("order", fd.order, ("reject_first", "average_first")),
        ma_window=fr.integer("ma_window", fd.ma_window, minimum=1, maximum=10_000),
        iqr_window=fr.integer("iqr_window", fd.iqr_window, minimum=4, maximum=10_000),
        iqr_k=fr.number("iqr_k", fd.iqr_k, minimum=0.0, strict_min=True),
        iqr_floor_counts=fr.number("iqr_floor_counts", fd.iqr_floor_counts, minimum=0.0),
        fast_window=fr.integer("fast_window", fd.fast_window, minimum=1, maximum=1_000),
    )
    fr.check_unknown()

    rr = _Reader(file, _table(file, doc, "ranging"), "ranging.")
    ranging = RangingConfig(max_distance_mm=rr.number("max_distance_mm", 5.0, minimum=0.0, strict_min=True))
    rr.check_unknown()

    zr = _Reader(file, _table(file, doc, "zones"), "zones.")
    zd = ZoneConfig()
    # Safety-relevant keys have bounds: a stale reading older than 1 s, a dwell longer than 10 s or
    # thresholds beyond what any unit can range are mistakes, not settings.
    zones = ZoneConfig(
        intrusion_mm=zr.number("intrusion_mm", zd.intrusion_mm, minimum=0.0, maximum=50.0),
        warning_mm=zr.number("warning_mm", zd.warning_mm, minimum=0.0, maximum=50.0),
        stale_s=zr.number("stale_s", zd.stale_s, minimum=0.0, strict_min=True, maximum=1.0),
        max_age_s=zr.number("max_age_s", zd.max_age_s, minimum=0.0, strict_min=True, maximum=3600.0),
        hysteresis_mm=zr.number("hysteresis_mm", zd.hysteresis_mm, minimum=0.0, maximum=5.0),
        release_samples=zr.integer("release_samples", zd.release_samples, minimum=1, maximum=1000),
        max_approach_mm_s=zr.number("max_approach_mm_s", zd.max_approach_mm_s, minimum=0.0, maximum=10_000.0),
    )
    zr.check_unknown()
    health = _health_from(file, doc)
    tr = _Reader(file, _table(file, doc, "tissue"), "tissue.")
    td = TissueConfig()
    tissue = TissueConfig(
        reflectance_min_rel=tr.number("reflectance_min_rel", td.reflectance_min_rel, minimum=0.05, maximum=1.0),
        reflectance_max_rel=tr.number("reflectance_max_rel", td.reflectance_max_rel, minimum=1.0, maximum=20.0),
        max_tilt_deg=tr.number("max_tilt_deg", td.max_tilt_deg, minimum=0.0, maximum=80.0),
        tilt_exponent=tr.number("tilt_exponent", td.tilt_exponent, minimum=0.0, maximum=5.0),
    )
    tr.check_unknown()
    if zones.warning_mm <= zones.intrusion_mm:
        raise ConfigError(f"{file}: zones.warning_mm = {zones.warning_mm}: expected a number > "
                          f"zones.intrusion_mm = {zones.intrusion_mm}")
    if ranging.max_distance_mm <= zones.warning_mm:
        raise ConfigError(f"{file}: ranging.max_distance_mm = {ranging.max_distance_mm}: expected a number > "
                          f"zones.warning_mm = {zones.warning_mm} (out of range must be beyond warning)")

    if zones.hysteresis_mm >= zones.warning_mm - zones.intrusion_mm:
        raise ConfigError(f"{file}: zones.hysteresis_mm = {zones.hysteresis_mm}: expected less than "
                          f"zones.warning_mm - zones.intrusion_mm = {zones.warning_mm - zones.intrusion_mm:g}")
    return Config(segments=tuple(segments), rings=tuple(rings), filter=filt, ranging=ranging,
                  zones=zones, health=health, tissue=tissue, rate_hz=rate_hz, led_line=led_line,
                  source=file)


def _health_from(file: str, doc: dict[str, Any]) -> HealthConfig:
    hr = _Reader(file, _table(file, doc, "health"), "health.")
    hd = HealthConfig()
    health = HealthConfig(
        enabled=hr.boolean("enabled", hd.enabled),
        rail_low_counts=hr.number("rail_low_counts", hd.rail_low_counts),
        rail_high_counts=hr.number("rail_high_counts", hd.rail_high_counts),
        rail_samples=hr.integer("rail_samples", hd.rail_samples, minimum=1, maximum=100_000),
        rail_high_samples=hr.integer("rail_high_samples", hd.rail_high_samples, minimum=1, maximum=100_000),
        stuck_samples=hr.integer("stuck_samples", hd.stuck_samples, minimum=2, maximum=100_000),
        band_margin_frac=hr.number("band_margin_frac", hd.band_margin_frac, minimum=0.0),
        jump_counts=hr.number("jump_counts", hd.jump_counts, minimum=0.0, strict_min=True),
        jump_min_units=hr.integer("jump_min_units", hd.jump_min_units, minimum=2),
        jump_hold_s=hr.number("jump_hold_s", hd.jump_hold_s, minimum=0.0),
        max_frames_lost=hr.integer("max_frames_lost", hd.max_frames_lost, minimum=0),
        link_recover_frames=hr.integer("link_recover_frames", hd.link_recover_frames, minimum=1,
                                       maximum=100_000),
        probe_max_counts=hr.number("probe_max_counts", hd.probe_max_counts, minimum=0.0),
        probe_silent_counts=hr.number("probe_silent_counts", hd.probe_silent_counts, minimum=0.0),
        probe_frames=hr.integer("probe_frames", hd.probe_frames, minimum=1, maximum=16),
        probe_window=hr.integer("probe_window", hd.probe_window, minimum=1, maximum=16),
        probe_open_frac=hr.number("probe_open_frac", hd.probe_open_frac, minimum=0.0, strict_min=True),
        led_min_counts=hr.number("led_min_counts", hd.led_min_counts, minimum=0.0, maximum=1023.0),
        led_max_counts=hr.number("led_max_counts", hd.led_max_counts, minimum=0.0, maximum=1023.0),
        dark_max_counts=hr.number("dark_max_counts", hd.dark_max_counts, minimum=1.0, maximum=1023.0),
        dark_shift_max_counts=hr.number("dark_shift_max_counts", hd.dark_shift_max_counts, minimum=1.0,
                                        maximum=1023.0),
        dark_shift_frames=hr.integer("dark_shift_frames", hd.dark_shift_frames, minimum=1, maximum=1000),
        flicker_max_counts=hr.number("flicker_max_counts", hd.flicker_max_counts, minimum=1.0, maximum=1023.0),
        flicker_hold_s=hr.number("flicker_hold_s", hd.flicker_hold_s, minimum=0.0, maximum=60.0),
        fingerprint_check=hr.boolean("fingerprint_check", hd.fingerprint_check),
        fingerprint_frames=hr.integer("fingerprint_frames", hd.fingerprint_frames, minimum=1, maximum=1000),
        fingerprint_tolerance_frac=hr.number("fingerprint_tolerance_frac", hd.fingerprint_tolerance_frac,
                                             minimum=0.0, maximum=0.2, strict_min=True),
        drift_max_frac=hr.number("drift_max_frac", hd.drift_max_frac, minimum=0.0, maximum=0.9, strict_min=True),
        drift_smoothing_frames=hr.integer("drift_smoothing_frames", hd.drift_smoothing_frames, minimum=1,
                                          maximum=10_000),
        led_line_tolerance_frac=hr.number("led_line_tolerance_frac", hd.led_line_tolerance_frac, minimum=0.0,
                                          maximum=0.5, strict_min=True),
        led_rise_max_frac=hr.number("led_rise_max_frac", hd.led_rise_max_frac, minimum=0.0, maximum=0.9,
                                    strict_min=True),
    )
    hr.check_unknown()
    if health.probe_frames > health.probe_window:
        raise ConfigError(f"{file}: health.probe_frames = {health.probe_frames}: expected at most "
                          f"health.probe_window = {health.probe_window}")
    if health.led_max_counts <= health.led_min_counts:
        raise ConfigError(f"{file}: health.led_max_counts = {health.led_max_counts}: expected a number > "
                          f"health.led_min_counts = {health.led_min_counts}")
    if health.rail_high_counts <= health.rail_low_counts:
        raise ConfigError(f"{file}: health.rail_high_counts = {health.rail_high_counts}: expected a number > "
                          f"health.rail_low_counts = {health.rail_low_counts}")
    return health


def config_to_doc(config: Config) -> dict[str, Any]:
    """The configuration as the document :func:`config_from_dict` reads: the one codec.

    TOML files, recordings and the Python API share it: ``config_from_dict(config_to_doc(c)) == c``
    for every valid configuration, exactly (angles are written in radians, ``*_rad``, so no
    degree conversion rounds them). ``source`` is not part of the document.
    """
    def table(obj: Any, skip: tuple[str, ...] = ()) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(obj):
            if f.name in skip:
                continue
            v = getattr(obj, f.name)
            if isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, Path):
                v = str(v)
            out[f.name] = v
        return out

    rings = []
    for r in config.rings:
        t = table(r, skip=("calibration",))
        if r.calibration is not None:
            t["calibration"] = str(r.calibration)
        rings.append(t)
    return {"sampling": {"rate_hz": config.rate_hz, "led_line": config.led_line},
            "segments": [table(s) for s in config.segments],
            "rings": rings, "filter": table(config.filter), "ranging": table(config.ranging),
            "zones": table(config.zones), "health": table(config.health), "tissue": table(config.tissue)}


def config_to_toml(config: Config) -> str:
    """The configuration as TOML text that :func:`load_config` reads back to an equal configuration."""
    import tomli_w

    return tomli_w.dumps(config_to_doc(config))


def default_config_text() -> str:
    """The shipped default configuration file, as text."""
    return resources.files("circumsense").joinpath("data", DEFAULT_CONFIG_NAME).read_text(encoding="utf-8")


def load_config(path: str | Path | None = None) -> Config:
    """Load and validate a configuration file; ``None`` loads the shipped defaults.

    Raises
    ------
    ConfigError
        One line naming the file, the key, the value and what was expected.
    """
    if path is None:
        text, file, base = default_config_text(), f"<circumsense>/{DEFAULT_CONFIG_NAME}", None
    else:
        p = Path(path)
        file, base = str(p), p.parent
        text = read_user_file(p, "configuration", ConfigError, encoding="utf-8-sig")  # a BOM (Notepad) is fine
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{file}: not valid TOML ({exc})") from None
    return config_from_dict(doc, file=file, base_dir=base)
