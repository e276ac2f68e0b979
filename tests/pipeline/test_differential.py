"""The pipeline against reference outputs recorded before the frame-loop redesign.

tools/record_pipeline_reference.py ran the pipeline as it was before its hot path was rewritten on
fixed, seeded frame streams at 1, 4, 65 and 512 units (readings from the radiometric simulator, so
the fitted curve is not the truth; noise, spikes, probes, a missing sample, a frozen and a grounded
unit, an ambient jump, lost frames, a CRC error and a closed port, frames without actuation) and
stored every map update. The redesigned pipeline must reproduce them: zones, statuses and the
kind of reason of unknown units exactly, gaps and filtered readings to 1e-9, positions to 1e-4 mm (they
were stored as float32).

The old pipeline knew neither tissue unlike its calibration target nor the sensor's near branch,
so the new one runs here with both out of play: ``[tissue]`` exactly the calibration target
(reflectance 1, no tilt) and the sensors recessed behind their sleeves (``optical_offset_mm``
0.8 mm: the near branch unreachable), with the old fast window (5 samples; the default is now 3).
With them in play the zones change on purpose
(tests/mapping/test_zones.py, the safety audit).
"""

from __future__ import annotations

import json
import logging
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from circumsense import health_kernel, ranging_kernel
from circumsense.calibration import calibration_from_dict
from circumsense.config import config_from_dict
from circumsense.filtering import filter_kernel
from circumsense.kinematics import pose_kernel
from circumsense.mapping import zone_kernel
from circumsense.messages import RawFrame, Zone
from circumsense.pipeline import Pipeline

REF = Path(__file__).resolve().parents[1] / "reference" / "pipeline"


@dataclass(frozen=True)
class _Link:
    crc_errors: int
    connected: bool


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("n_units", [1, 4, 65, 512])
def test_pipeline_reproduces_the_reference_outputs(n_units: int, compiled: bool, caplog: pytest.LogCaptureFixture,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """With the numpy code and with every compiled stage (numba; skipped without it)."""
    caplog.set_level(logging.ERROR)
    meta = json.loads((REF / f"stream_{n_units}.json").read_text())
    ref = np.load(REF / f"stream_{n_units}.npz")
    doc = tomllib.loads(meta["config_toml"])
    doc["tissue"] = {"reflectance_min_rel": 1.0, "reflectance_max_rel": 1.0, "max_tilt_deg": 0.0}
    doc.setdefault("filter", {})["fast_window"] = 5  # the reference outputs' setting
    for ring in doc["rings"]:
        ring["optical_offset_mm"] = 0.8
    config = config_from_dict(doc, file=f"<reference {n_units}>")
    pipe = Pipeline(config, calibration_from_dict(meta["calibration"]))
    slots = [(zone_kernel, "KERNEL"), (health_kernel, "KERNEL"), (filter_kernel, "KERNEL"),
             (ranging_kernel, "BAND_KERNEL"), (ranging_kernel, "GAP_KERNEL"), (pose_kernel, "POSE_KERNEL"),
             (pose_kernel, "RAY_KERNEL")]
    if compiled:
        pytest.importorskip("numba")
        kernels = [zone_kernel.build(), health_kernel.build(pipe.health), filter_kernel.build(),
                   *ranging_kernel.build(), *pose_kernel.build()]
        assert None not in kernels, "numba is installed but a kernel did not compile"
    else:
        kernels = [None] * len(slots)
    for (module, name), kernel in zip(slots, kernels, strict=True):
        monkeypatch.setattr(module, name, kernel)
    links = {int(i): _Link(int(c), bool(k)) for i, c, k in
             zip(ref["link_index"], ref["link_crc"], ref["link_connected"], strict=True)}
    table = meta["reasons"]
    n_frames = ref["t_s"].shape[0]
    for i in range(n_frames):
        if i in links:
            pipe.set_link_health(links[i])
        frame = RawFrame(t_s=float(ref["t_s"][i]), seq=int(ref["seq"][i]),
                         readings_counts=ref["readings_counts"][i].copy(),
                         cable_lengths_mm=ref["cable_lengths_mm"][i].copy(),
                         device_t_us=int(ref["device_t_us"][i]), probe_counts=ref["probe_counts"][i].copy())
        u = pipe.step(frame)
        where = f"{n_units} units, frame {i}"
        np.testing.assert_array_equal(u.zones, ref["out_zones"][i], err_msg=where)
        np.testing.assert_array_equal(u.status, ref["out_status"][i], err_msg=where)
        unknown = [z == Zone.UNKNOWN for z in u.zones.tolist()]
        # the kind of each reason (its words before the first colon: "stuck", "link", ...), as its wording
        # has been made plainer since
        got = [r.split(":")[0] for r, k in zip(u.reasons, unknown, strict=True) if k]
        assert got == [table[k].split(":")[0] for k, z in zip(ref["reasons_idx"][i], unknown, strict=True) if z], where
        for name in ("gap_mm", "filtered_counts"):
            np.testing.assert_allclose(getattr(u, name), ref[f"out_{name}"][i], rtol=1e-9, atol=1e-9,
                                       err_msg=f"{where}: {name}")
        for name in ("p_world_sensor_mm", "o_world_sensor", "p_world_obstacle_mm", "T_world_disk"):
            np.testing.assert_allclose(getattr(u, name), ref[f"out_{name}"][i], rtol=0, atol=1e-4,
                                       err_msg=f"{where}: {name}")
