"""The figures of the README and docs/ against a fresh run (tolerances and their sources: tests/doc_figures.py).

Here: the cheap commands (attainable, openloop), the fuzz counts, the shipped μ campaign, and the stamps of the
speed figures. The other sources are checked beside the module fixtures that already run them, so that nothing runs
twice: ``fahex-sitl design`` in tests/test_design.py, ``fahex-sitl analyze`` in tests/test_mu.py, the scenarios
and the 200-draw Monte Carlo in tests/test_scenarios.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from doc_figures import TOLERANCES, documented, mismatches, rd, unstamped
from sitl_helpers import ROOT, fahex_cli


def _cli_json(*args: str) -> dict:
    r = fahex_cli([*args, "--json", "--no-plots"], timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_every_documented_source_is_known_and_checked_somewhere():
    used = rd.used_sources()
    assert set(used) <= set(rd.SOURCES), sorted(set(used) - set(rd.SOURCES))
    checked = {r.source for r in TOLERANCES}
    measured = {n for n, s in rd.SOURCES.items() if s.measured}
    assert set(used) - measured <= checked, sorted(set(used) - measured - checked)


def test_speed_figures_carry_the_date_and_machine_they_were_measured_on():
    assert unstamped() == []
    assert any(rd.is_measured(src, path) for _, src, path, _, _ in documented())


def test_the_marker_formats_read_back():
    for text, fmt, value in (("0.6751", ".4f", 0.6751), ("16.0%", ".1%", 0.16), ("10,000", ",d", 10000),
                             ("+8", "1e3*+.0f", 0.008), ("8e-13", ".0e", 8e-13)):
        assert rd.parse_shown(text, fmt) == pytest.approx(value)
        assert rd.format_value(value, fmt) == text
    assert rd.resolution("0.6751", ".4f") == pytest.approx(5e-5)
    assert rd.resolution("16.0%", ".1%") == pytest.approx(5e-4)


def test_attainable_figures():
    assert mismatches("attainable", _cli_json("attainable")) == []


def test_openloop_figures():
    assert mismatches("openloop", _cli_json("openloop")) == []


def test_fuzz_counts():
    assert mismatches("fuzz", rd.fuzz_counts()) == []


def test_shipped_mu_campaign_figures():
    """The linearised check of all 11,000 draws of the shipped campaign, recomputed (a few seconds: the draws are
    pure functions of seed and index); the nonlinear flights on a seeded subsample of 32 per box, whose worst error
    must stay within the documented maximum over all flights, and all of which must complete."""
    from fahex_sitl.campaign.flight import fly, linear_check
    from fahex_sitl.campaign.report import _where
    from fahex_sitl.campaign.spec import PARAMETERS, flights, load_campaign

    path = ROOT / rd.MU_CAMPAIGN
    c = load_campaign(path)
    combos = {}
    rng = np.random.default_rng(25)
    for box in c.boxes:
        fl = [f for f in flights(path, c) if f.box == box.name]
        rows = []
        for f in fl:
            row = {f"f_{p}": x for p, x in zip(PARAMETERS, f.factors)}
            row.update(linear_check(f.vehicle_path, f.factors, c.sector.sigma, c.sector.zeta_min))
            rows.append(row)
        bad = [r for r in rows if not r["lin_in_sector"]]
        flown = [fly(fl[i]) for i in sorted(rng.choice(len(fl), 32, replace=False))]
        n = len(rows)
        combos[f"{fl[0].scenario}|{fl[0].vehicle}|{box.name}|{fl[0].failure}"] = {
            "flights": n, "leave_sector": len(bad), "leave_sector_fraction": len(bad) / n,
            "destabilised": sum(not r["lin_stable"] for r in rows),
            "worst_lin_min_damping": min(r["lin_min_damping"] for r in rows),
            "worst_lin_max_real": max(r["lin_max_real"] for r in rows),
            # the document counts every flight completed: so must every flight of the subsample be
            "status": {"completed": n if all(r["status"] == "completed" for r in flown) else -1},
            "max_pos_error": {"max": max(r["max_pos_error"] for r in flown)},
            **({"where": _where(rows, bad)} if bad else {})}
    assert mismatches("campaign_mu", {"combinations": combos}) == []
    # its mu margins are analyze's (compared with a fresh analysis in tests/test_mu.py): the documents agree
    shown = {path: (fmt, text) for _, src, path, fmt, text in documented() if src in ("campaign_mu", "analyze")}
    for key in ("modal_margin", "rs_margin"):
        campaign_fmt, campaign_text = shown[f"mu_margins/{key}"]
        analyze_fmt, analyze_text = shown[key]
        assert rd.parse_shown(campaign_text, campaign_fmt) == pytest.approx(
            rd.parse_shown(analyze_text, analyze_fmt), abs=rd.resolution(campaign_text, campaign_fmt)
            + rd.resolution(analyze_text, analyze_fmt))
