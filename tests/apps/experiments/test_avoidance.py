"""Experiment section ``avoidance``: the results.json contract and the headline claim on one run each."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from circumsense.apps.experiments import SECTIONS
from circumsense.apps.experiments import avoidance as section
from circumsense.apps.experiments.base import ExperimentContext
from circumsense.config import load_config

KEYS = {"runs", "contacts_on", "contacts_off", "intrusion_time_s_on", "intrusion_time_s_off", "min_clearance_mm_on"}


def test_section_results_and_report(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One drawn run per scenario (as the quick run): every scenario reports the contract keys; the
    controller avoids contact in each and spends less time in intrusion than the open-loop command."""
    monkeypatch.setattr(section, "QUICK_RUNS", 1)
    seen: list[float] = []
    ctx = ExperimentContext(config=load_config(), out_dir=tmp_path, quick=True, seed=0,
                            progress=lambda name, f: seen.append(f))
    out = section.run(ctx)
    assert "avoidance" in SECTIONS
    res = out.results["avoidance"]
    assert set(res) == {"lumen", "bulge", "plate"}
    for r in res.values():
        assert KEYS <= set(r)
        assert r["runs"] == 1
        assert r["contacts_on"] == 0
        assert r["intrusion_time_s_on"] < r["intrusion_time_s_off"]
        assert r["min_clearance_mm_on"] > 0 > r["min_clearance_mm_off"]
    dark = out.results["avoidance_darkest_tissue"]
    assert set(dark) == {"lumen", "bulge", "plate"} and all(KEYS <= set(r) and r["runs"] == 1 for r in dark.values())
    # the same draws on darker tissue: the sensors read farther, so the controller holds back no more
    assert all(dark[n]["min_clearance_mm_on"] <= res[n]["min_clearance_mm_on"] + 0.3 for n in dark)
    assert "### On the darkest tissue" in out.report_md
    assert out.report_md.startswith("## Avoidance")
    assert "| lumen | 1 |" in out.report_md
    assert seen and seen[-1] == pytest.approx(1.0)
    json.dumps(out.results)  # plain JSON types
