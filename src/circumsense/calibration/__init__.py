"""Calibration: the logistic sensor curve, fitting it, and the calibration file (SPEC §3.5).

The model and its inverse (:mod:`.model`) are pure numpy and broadcast over
units; fitting (:mod:`.fit`) imports scipy lazily; :mod:`.file` holds all
units together and reads/writes the versioned JSON file; :mod:`.points` reads
and writes the points CSV of a displacement-stage run.
"""

from circumsense.calibration.file import (
    Calibration,
    CalibrationArrays,
    calibration_from_dict,
    fit_calibration,
    load_calibration,
)
from circumsense.calibration.fit import MODELS, UnitCalibration, ValidBand, fit_unit, sigma_gap_mm
from circumsense.calibration.model import (
    PARAM_NAMES,
    LogisticParams,
    gap_from_reading,
    jacobian_wrt_params,
    reading_from_gap,
    slope_from_gap,
)
from circumsense.calibration.points import read_points_csv, write_points_csv

__all__ = [
    "MODELS",
    "PARAM_NAMES",
    "Calibration",
    "CalibrationArrays",
    "LogisticParams",
    "UnitCalibration",
    "ValidBand",
    "calibration_from_dict",
    "fit_calibration",
    "fit_unit",
    "gap_from_reading",
    "jacobian_wrt_params",
    "load_calibration",
    "read_points_csv",
    "reading_from_gap",
    "sigma_gap_mm",
    "slope_from_gap",
    "write_points_csv",
]
