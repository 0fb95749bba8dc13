"""The figures the README and docs/ quote, against a fresh run of the command that makes them.

The markers and their formats are those of ``tools/refresh_docs.py`` (imported from there). Each documented value
is compared with the fresh run's within the larger of

- the tolerance of the method that makes it (:data:`TOLERANCES`, each with its source), and
- half a unit of the last digit the document shows (a document cannot be closer than it prints).

A marker of a source with no rule for its path is a failure: every documented figure is checked or says why not.
Speed figures (``refresh_docs.is_measured``) are never compared: they must carry the date and machine of their
measurement (a stamp of their group in the same file).
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import refresh_docs as rd  # noqa: E402

__all__ = ["Rule", "TOLERANCES", "documented", "mismatches", "unstamped", "rd"]


@dataclass(frozen=True)
class Rule:
    """How a documented figure is compared: ``rel``/``abs`` tolerance, ``exact``, ``at_most``/``at_least`` (the
    document's figure bounds the fresh one from above/below, for a figure over a larger sample than the fresh run),
    or ``skip`` (not comparable with the fresh run); ``why`` gives the source of the tolerance."""

    source: str
    path: str           # a regular expression on the marker's path
    kind: str
    tol: float = 0.0
    why: str = ""


#: Every rule, first match wins.
TOLERANCES = (
    # fahex-sitl design (tests/test_design.py's fresh design)
    Rule("design", r"loops/\w+/gamma(_best)?$", "rel", 5e-3,
         "the best of seeded starts; the starts that reach it agree to 3e-5, and 0.5 % is the bar for 'the same "
         "optimum' on another machine (docs/design.md section 5)"),
    Rule("design", r"loops/\w+/gamma_full$", "rel", 1e-5,
         "full-order gamma bracketed by bisection to 1e-6, the criterion of the controller 0.1 % above it moves by "
         "<= 1e-6 per 1e-6 of gamma (docs/design.md section 5)"),
    Rule("design", r"loops/\w+/gamma_ratio$", "rel", 5e-3 + 1e-5, "the reduced and full-order tolerances above"),
    Rule("design", r"loops/\w+/(order|full_order|starts)$", "exact", why="set by the loop files"),
    Rule("design", r"loops/\w+/starts_at_best$", "abs", 1.0,
         "a start that ends near the 0.5 % edge of the best counts on one machine and not on another"),
    Rule("design", r"loops/\w+/(bandwidth_rad_s|min_damping|slowest_pole_real|channel_norms/.*)$|cascade/.*", "rel",
         0.05, "an optimum is not unique in its coefficients: the redesign's bar for the same controller "
               "(tests/test_design.py::test_redesign_reproduces_the_shipped_artifacts)"),
    # fahex-sitl analyze (tests/test_mu.py's run: --no-flight --draws 200)
    Rule("analyze", r"draws_\w+/(draws|min_damping|max_real)$", "skip",
         why="depends on --draws: the module fixture draws 200 per box, the documents quote the default 2000"),
    Rule("analyze", r"draws_\w+/violations$", "exact", why="no draw of a certified box may leave the sector"),
    Rule("analyze", r"^(nominal_gain|weighted_nominal_gain)$", "rel", 1e-6,
         "H-infinity norm by Hamiltonian level sets to 1e-7 (hinf_norm's tolerance)"),
    Rule("analyze", r"^(worst_case_gain|weighted_worst_case_gain|derived/worst_over_nominal)$", "rel", 1e-4,
         "gamma bisection: 16 halvings of the log-bracket from nominal to 20x (robust/worstcase.py), < 1e-4"),
    Rule("analyze", r"^(modal_margin|mu_upper|rs_margin)$", "rel", 1e-4,
         "the D-G upper bound minimised by BFGS on a fixed zoomed grid; runs on other BLAS agree to ~1e-6"),
    Rule("analyze", r"^mu_lower$", "rel", 1e-3, "a local maximum of rho_R(QM) from seeded power-iteration starts"),
    Rule("analyze", r"^rs_mu_infinity$", "rel", 1e-9, "mu of the high-frequency limit, a closed form"),
    Rule("analyze", r"frequency_rad_s$", "rel", 1e-3, "the frequency of a peak on the refined grid"),
    Rule("analyze", r"modal_worst_pole_distance$", "at_most", 1e-8,
         "the lower bound's delta puts a pole on the sector boundary to rounding: any value below 1e-8"),
    # fahex-sitl attainable / openloop: closed forms and a fixed-step integration
    Rule("attainable", r".*", "rel", 1e-9, "closed forms of the geometry (vertex enumeration, linear algebra)"),
    Rule("openloop", r".*", "rel", 1e-6, "fixed-step RK4 against the linearisation, deterministic"),
    # fahex-sitl scenario / montecarlo: seeded, fixed-step flights
    Rule("scenario_5_1", r".*", "rel", 1e-6, "a seeded fixed-step flight: deterministic up to floating point"),
    Rule("scenario_5_2", r".*", "rel", 1e-6, "a seeded fixed-step flight: deterministic up to floating point"),
    Rule("scenario_rotor", r".*", "rel", 1e-6, "a seeded fixed-step flight: deterministic up to floating point"),
    Rule("montecarlo", r".*", "rel", 1e-6, "200 seeded draws (seed 0) of seeded flights: deterministic"),
    # the shipped mu campaign (tests/test_docs_numbers.py)
    Rule("campaign_mu", r"/(flights|status/completed)$", "exact", why="set by the campaign file (draws per box)"),
    Rule("campaign_mu", r"/(leave_sector|destabilised|leave_sector_fraction)$", "exact",
         why="the linearised check of every draw, recomputed for all of them"),
    Rule("campaign_mu", r"/worst_lin_(min_damping|max_real)$", "rel", 1e-9, "eigenvalues of every draw, recomputed"),
    Rule("campaign_mu", r"/where/", "rel", 1e-9, "means over the violating draws, recomputed"),
    Rule("campaign_mu", r"mu_margins/", "skip",
         why="analyze's margins (compared with a fresh analysis in tests/test_mu.py); the two copies in the "
             "documents agree (tests/test_docs_numbers.py)"),
    Rule("campaign_mu", r"/max_pos_error/max$", "at_least", 0.0,
         "the max over all flights: a seeded subsample of the flights, recomputed, must stay below it"),
    # tests/test_fuzz.py constants
    Rule("fuzz", r".*", "exact", why="constants of the fuzz tests"),
)


def rule_for(source: str, path: str) -> Rule | None:
    return next((r for r in TOLERANCES if r.source == source and re.search(r.path, path)), None)


def documented(source: str | None = None) -> list[tuple[str, str, str, str | None, str]]:
    """``(file, source, path, fmt, shown)`` of every value marker (of ``source``) in the README and docs/."""
    out = []
    for p in rd.DOCS:
        for src, path, fmt, shown, _ in rd.markers(p.read_text(encoding="utf-8")):
            if source is None or src == source:
                out.append((p.name, src, path, fmt, shown))
    return out


def mismatches(source: str, fresh: dict) -> list[str]:
    """What the documents say about ``source`` that the fresh JSON does not bear out (empty: all agree)."""
    fresh = rd.derive(source, fresh)
    bad = []
    items = documented(source)
    assert items, f"no documented figure of {source}"
    for doc, _, path, fmt, shown in items:
        if rd.is_measured(source, path):
            continue
        rule = rule_for(source, path)
        if rule is None:
            bad.append(f"{doc}: {source}/{path}: no tolerance rule (tests/doc_figures.py TOLERANCES)")
            continue
        if rule.kind == "skip":
            continue
        try:
            value = rd.lookup(fresh, path)
        except (KeyError, IndexError) as err:
            bad.append(f"{doc}: {source}/{path}: not in the fresh JSON ({err})")
            continue
        if isinstance(value, (bool, str)) or value is None:
            if rd.format_value(value, fmt) != shown.strip():
                bad.append(f"{doc}: {source}/{path}: shows {shown!r}, fresh run {rd.format_value(value, fmt)!r}")
            continue
        doc_value = rd.parse_shown(shown, fmt)
        slack = rd.resolution(shown, fmt) * (1 + 1e-9)       # a value at exactly half a unit rounds either way
        v = float(value)
        ok = {"exact": lambda: abs(doc_value - v) <= slack,
              "rel": lambda: abs(doc_value - v) <= max(rule.tol * abs(v), slack),
              "abs": lambda: abs(doc_value - v) <= max(rule.tol, slack),
              "at_most": lambda: doc_value <= rule.tol + slack and v <= rule.tol,
              "at_least": lambda: v <= doc_value + slack}[rule.kind]()
        if not (ok and math.isfinite(v)):
            bad.append(f"{doc}: {source}/{path}: shows {shown.strip()}, a fresh run gives "
                       f"{rd.format_value(v, fmt)} ({v!r}); tolerance: {rule.kind} {rule.tol:g} ({rule.why})")
    return bad


def unstamped() -> list[str]:
    """Speed figures without a stamp of their group in their file, and stamps that do not say when and where."""
    bad = []
    for p in rd.DOCS:
        text = p.read_text(encoding="utf-8")
        stamps = {m.group("group"): m.group("text") for m in rd.STAMP.finditer(text)}
        for g, t in stamps.items():
            if not rd.STAMP_FORMAT.match(t.strip()):
                bad.append(f"{p.name}: stamp {g}: {t!r} does not say 'measured|generated DATE on a N-core CPU "
                           f"(SYSTEM), fahex-sitl VERSION'")
        for source, path, _, _, _ in rd.markers(text):
            if rd.is_measured(source, path) and source not in stamps:
                bad.append(f"{p.name}: {source}/{path} is a measurement without a '<!--stamp {source}-->' in the file")
    return bad
