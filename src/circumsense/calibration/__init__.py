"""Calibration: each unit's sensor curve, fitting it, and the calibration file.

The curve families (:mod:`.model` -- the paper's logistic, :mod:`.power_law`, :mod:`.spline`) are
pure numpy and broadcast over units; fitting (:mod:`.fit`) imports scipy lazily; :mod:`.file`
holds all units together and reads/writes the versioned JSON file; :mod:`.curves` serves every
unit's curve as arrays to the ranging; :mod:`.points` reads and writes the points CSV of a
displacement-stage run.
"""

from circumsense.calibration.curves import Curves
from circumsense.calibration.file import (
    Calibration,
    CalibrationArrays,
    calibration_from_dict,
    detect_full_scale,
    fit_calibration,
    load_calibration,
)
from circumsense.calibration.fit import (
    AUTO,
    DEFAULT_MAX_SIGMA_MM,
    MODEL_CHOICES,
    MODELS,
    calibrate_unit,
    fit_unit,
    sigma_gap_mm,
)
from circumsense.calibration.model import (
    PARAM_NAMES,
    LogisticParams,
    gap_from_reading,
    jacobian_wrt_params,
    reading_from_gap,
    slope_from_gap,
)
from circumsense.calibration.points import (
    read_dark_fingerprints,
    read_led_fingerprints,
    read_points_csv,
    write_points_csv,
)
from circumsense.calibration.power_law import PowerLawParams
from circumsense.calibration.unit import (
    NEAR_MEASURED,
    NEAR_NONE,
    NEAR_UNKNOWN,
    Candidate,
    Fingerprint,
    KnownState,
    NearField,
    UnitCalibration,
    ValidBand,
)

__all__ = [
    "AUTO",
    "DEFAULT_MAX_SIGMA_MM",
    "MODELS",
    "MODEL_CHOICES",
    "NEAR_MEASURED",
    "NEAR_NONE",
    "NEAR_UNKNOWN",
    "PARAM_NAMES",
    "Calibration",
    "CalibrationArrays",
    "Candidate",
    "Curves",
    "Fingerprint",
    "KnownState",
    "LogisticParams",
    "NearField",
    "PowerLawParams",
    "UnitCalibration",
    "ValidBand",
    "calibrate_unit",
    "calibration_from_dict",
    "detect_full_scale",
    "fit_calibration",
    "fit_unit",
    "gap_from_reading",
    "jacobian_wrt_params",
    "load_calibration",
    "read_dark_fingerprints",
    "read_led_fingerprints",
    "read_points_csv",
    "reading_from_gap",
    "sigma_gap_mm",
    "slope_from_gap",
    "write_points_csv",
]
