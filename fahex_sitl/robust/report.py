"""``fahex-sitl analyze``: the μ-analysis of paper Sect. 4.3 on our cascade, beside the paper's figures.

Runs, on the shipped artifacts (continuous controllers) at hover with the ±20 % box of Eq. (17):
robust stability margin (μ on jω), modal margin (μ on the boundary of {Re s < −0.6, ζ > 0.55}), worst-case
‖d → z₁‖∞ of the thrust loop, then the cross-checks: eigenvalues of random draws in the box scaled by the
certified margins, and the critical parameter combination flown in the nonlinear closed loop at 0.9× and 1.1× its size.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..design.analysis import damping
from ..design.pool import map_in_order, n_workers
from .lft import cascade_lft, thrust_lft
from .modal import check_boundary_pole, in_sector, modal_margin, stability_margin
from .worstcase import worst_case_gain

__all__ = ["run_analysis", "format_report", "plot_analysis", "PAPER"]

PAPER = {"modal_margin": 1.04, "mu_upper_modal": 0.96, "worst_case_gain": 0.0189, "nominal_gain": 0.0180,
         "sigma": 0.6, "zeta_min": 0.55}


def _draws(unc, scale: float, n: int, rng: np.random.Generator, sigma: float | None, zeta: float | None) -> dict:
    bad, worst_re, worst_z = 0, -np.inf, np.inf
    for _ in range(n):
        d = scale * rng.uniform(-1.0, 1.0, len(unc.params))
        p = unc.close(d).poles()
        worst_re = max(worst_re, float(p.real.max()))
        worst_z = min(worst_z, float(np.min(damping(p))))
        ok = in_sector(p, sigma, zeta) if sigma is not None else bool(np.all(p.real < 0))
        bad += 0 if ok else 1
    return {"draws": n, "box": float(scale), "violations": bad, "max_real": worst_re, "min_damping": worst_z}


def _fly(vehicle, arts, unc, delta: np.ndarray, seconds: float = 8.0) -> dict:
    """Fly the parameter combination δ in the nonlinear closed loop from hover, with a 0.5 s torque pulse, with the
    controllers ``arts`` (read once by the caller)."""
    from ..model.params import hover_state
    from ..sim.closed_loop import ClosedLoop
    from ..sim.layout import DIST_TORQUE

    val = unc.values(delta)
    tau = np.array([val[f"tau{i}"] for i in range(1, 7)])
    cl = ClosedLoop(vehicle, arts, time_constants=tau, mass_scale=val["m"] / vehicle.mass,
                    inertia_scale=np.array([val["Ixx"], val["Iyy"], val["Izz"]]) / np.asarray(vehicle.inertia),
                    state=hover_state(vehicle, (0.0, 0.0, -5.0)), log_capacity=int(seconds * 500) + 10)
    cl.arm()
    for ax in range(3):
        cl.add_disturbance(0.5, 0.6, DIST_TORQUE, ax, 0.05)
    cl.advance(seconds)
    eu = cl.logged("euler")
    t = cl.logged("t")[:, 0]
    def peak(mask):  # a flight that diverged early has no samples in the window: its peak is unknown (nan)
        return float(np.abs(eu[mask]).max()) if np.any(mask) else np.nan

    early = peak((t > 1.0) & (t < 3.0))
    late = peak(t > seconds - 2.0)
    return {"diverged": cl.diverged, "att_peak_1_3s_rad": float(early), "att_peak_last2s_rad": float(late),
            "growing": bool(late > early) or bool(cl.diverged) or not np.isfinite(late)}


def _call(task):
    fn, args, kw = task
    return fn(*args, **kw)


def _margins(v, arts, unc, k: float, lateral_mode: str, rs, md, wc, wc_w) -> dict:
    """The record of the nominal poles, the two μ margins and the two worst-case gains."""
    p0 = unc.N.poles()
    return {
        "uncertain_parameters": [p.name for p in unc.params], "k": k, "lateral_mode": lateral_mode,
        "nominal_slowest_real": float(p0.real.max()), "nominal_min_damping": float(np.min(damping(p0))),
        "rs_margin": rs.margin, "rs_margin_achieved": rs.margin_upper, "rs_mu_upper": rs.mu_upper,
        "rs_mu_lower": rs.mu_lower, "rs_gap": rs.gap, "rs_frequency_rad_s": float(rs.s_peak.imag),
        "rs_worst_frequency_rad_s": float(rs.s_worst.imag),
        "rs_worst_delta": None if rs.worst_delta is None else rs.worst_delta.tolist(),
        "modal_margin": md.margin, "modal_margin_achieved": md.margin_upper, "mu_upper": md.mu_upper,
        "mu_lower": md.mu_lower, "mu_gap": md.gap, "modal_point": [md.s_peak.real, md.s_peak.imag],
        "modal_worst_point": [md.s_worst.real, md.s_worst.imag],
        "modal_worst_delta": None if md.worst_delta is None else md.worst_delta.tolist(),
        "worst_case_gain": wc.upper, "worst_case_gain_lower": wc.lower, "worst_case_gap": wc.gap,
        "worst_case_frequency_rad_s": wc.upper_w, "worst_case_delta": wc.lower_delta.tolist(),
        "worst_case_parameters": dict(zip([p.name for p in thrust_lft(v, arts, k=k).params],
                                          (1.0 + k * wc.lower_delta).tolist())),
        "nominal_gain": wc.nominal, "nominal_gain_frequency_rad_s": wc.nominal_w,
        "gain_channel": "thrust loop d -> e (unweighted tracking error), with the rotor lags",
        "weighted_nominal_gain": wc_w.nominal, "weighted_nominal_gain_frequency_rad_s": wc_w.nominal_w,
        "weighted_worst_case_gain": wc_w.upper, "weighted_worst_case_gain_lower": wc_w.lower,
        "weighted_worst_case_frequency_rad_s": wc_w.upper_w,
        "design_gain_no_actuator": float(arts["thrust"].design["channel_norms"]["d->z1"]),
        "paper": PAPER,
    }


def _fly_critical(out: dict, v, arts, unc, worst, k: float, fly: bool, step) -> None:
    """Fly 0.9 and 1.1 times the destabilising δ of the stability margin (``worst``) in the nonlinear closed loop,
    with the analysed controllers; the figures go into ``out``."""
    # the destabilising δ is flown only where it is a vehicle: at 1.1 × δ every parameter must stay positive
    # (1 + k δ > 0); beyond, the LFT's inverse parameters 1/m, 1/I, 1/τ have no physical meaning
    flyable = worst is not None and float(np.max(np.abs(1.1 * k * worst))) < 1.0
    if fly and flyable:
        out["flight_rs_0.9"] = _fly(v, arts, unc, 0.9 * worst)
        step("flight at 0.9 x the critical delta")
        out["flight_rs_1.1"] = _fly(v, arts, unc, 1.1 * worst)
        step("flight at 1.1 x the critical delta")
    elif fly:
        low = 1.0 + 1.1 * float(np.min(k * worst)) if worst is not None else 0.0
        out["flights_skipped"] = ("the destabilising parameter combination lies beyond the physical range (at 1.1 x "
                                  f"it, a parameter is {100 * low:.0f} % of its nominal value)"
                                  if worst is not None else "no destabilising combination found")
        step("flights skipped (beyond the physical range)")   # the bar counted them: it ends full
        step("flights skipped (beyond the physical range)")


def run_analysis(vehicle=None, artifacts=None, *, k: float = 0.2, draws: int = 2000, seed: int = 0,
                 fly: bool = True, lateral_mode: str = "force_first", workers: int | None = None,
                 bar=None) -> dict:
    """All figures of the analysis as one JSON-able dict (see the module docstring). ``bar``: a progress bar
    (tqdm's ``total``/``update``) advanced after each step."""

    def step(name: str) -> None:
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update()

    if bar is not None:
        bar.total = 4 + 3 + (2 if fly else 0)
        bar.refresh()
    from ..control.artifact import load_cascade
    from ..model.vehicle import default_vehicle

    t0 = time.perf_counter()
    v = default_vehicle() if vehicle is None else vehicle
    arts = load_cascade(vehicle_hash=v.hash(), dt=0.002) if artifacts is None else artifacts
    unc = cascade_lft(v, arts, k=k, lateral_mode=lateral_mode)
    # four independent computations, two at a time (one per core here): results do not depend on where they ran
    tasks = [(stability_margin, (unc,), {}),
             (modal_margin, (unc, PAPER["sigma"], PAPER["zeta_min"]), {}),
             (worst_case_gain, (thrust_lft(v, arts, k=k, weighted=False),), {}),  # unweighted ‖d → e‖ (paper 0.0180)
             # the Eq. (12) channel W_e S_d W_d peaks at DC, where m and τ do not act: a coarse grid shows it
             (worst_case_gain, (thrust_lft(v, arts, k=k),), {"w": np.r_[0.0, np.logspace(-3, 3, 13)]})]
    rs, md, wc, wc_w = map_in_order(_call, tasks, n_workers(workers, len(tasks)), lambda t, _r: step(t[0].__name__))
    rng = np.random.default_rng(seed)
    out = _margins(v, arts, unc, k, lateral_mode, rs, md, wc, wc_w)
    if rs.worst_delta is not None:
        out["rs_worst_pole_distance"] = check_boundary_pole(unc, rs.worst_delta, rs.s_worst)
    if md.worst_delta is not None:
        out["modal_worst_pole_distance"] = check_boundary_pole(unc, md.worst_delta, md.s_worst)
    out["draws_modal_box"] = _draws(unc, md.margin, draws, rng, PAPER["sigma"], PAPER["zeta_min"])
    step("draws in the modal box")
    out["draws_rs_box"] = _draws(unc, rs.margin, draws // 2, rng, None, None)
    step("draws in the stability box")
    out["draws_unit_box"] = _draws(unc, 1.0, draws // 2, rng, PAPER["sigma"], PAPER["zeta_min"])
    step("draws in the unit box")
    out["rs_mu_infinity"] = rs.mu_inf
    _fly_critical(out, v, arts, unc, rs.worst_delta, k, fly, step)
    out["_curves"] = {"rs_w": rs.sweep.s.imag, "rs_up": rs.sweep.upper, "rs_lo": rs.sweep.lower,
                      "md_s": md.sweep.s, "md_up": md.sweep.upper, "md_lo": md.sweep.lower,
                      "wc_w": wc.w, "wc_up": wc.upper_curve, "wc_nom": wc.nominal_curve,
                      "wcw_w": wc_w.w, "wcw_up": wc_w.upper_curve, "wcw_nom": wc_w.nominal_curve}
    out["seconds"] = time.perf_counter() - t0
    return out


def format_report(r: dict) -> str:
    """The table beside the paper's figures."""
    p = r["paper"]
    lines = [f"mu-analysis at hover, {len(r['uncertain_parameters'])} real parameters "
             f"({', '.join(r['uncertain_parameters'])}) each +-{100 * r['k']:.0f} % (Eq. 17); cascade "
             f"'{r['lateral_mode']}', continuous controllers, first-order motors",
             f"{'quantity':44s} {'ours':>12s} {'paper':>10s}",
             f"{'modal margin (Re<-0.6, zeta>0.55)':44s} {r['modal_margin']:12.4f} {p['modal_margin']:10.2f}",
             f"{'  mu upper / lower on the sector boundary':44s} {r['mu_upper']:6.3f}/{r['mu_lower']:5.3f} "
             f"{p['mu_upper_modal']:10.2f}",
             f"{'  gap (upper-lower)/upper':44s} {r['mu_gap']:12.2e}",
             f"{'robust stability margin':44s} {r['rs_margin']:12.4f} {'-':>10s}"
             + ("  (bounded by mu at s = inf: 1/m, 1/I, 1/tau reach 0 at this size)"
                if r.get("rs_mu_infinity", 0) >= r["rs_mu_upper"] * (1 - 1e-9) else ""),
             f"{'  mu upper / lower on jw, at w (rad/s)':44s} {r['rs_mu_upper']:6.3f}/{r['rs_mu_lower']:5.3f} "
             f"  w={r['rs_frequency_rad_s']:.2f}",
             f"{'  gap':44s} {r['rs_gap']:12.2e}",
             f"{'worst-case ||d->e|| thrust loop (upper)':44s} {r['worst_case_gain']:12.5f} "
             f"{p['worst_case_gain']:10.4f}",
             f"{'  lower (best delta found) / gap':44s} {r['worst_case_gain_lower']:12.5f} {r['worst_case_gap']:.1e}",
             f"{'  at':44s} " + ", ".join(f"{n} {100 * (v - 1):+.0f} %" for n, v in r["worst_case_parameters"].items()),
             f"{'nominal ||d->e|| (with motors), at w rad/s':44s} {r['nominal_gain']:12.5f} {p['nominal_gain']:10.4f}"
             f"  w={r['nominal_gain_frequency_rad_s']:.2f}",
             f"{'weighted ||W_e S_d W_d|| nominal / worst':44s} {r['weighted_nominal_gain']:6.4f}/"
             f"{r['weighted_worst_case_gain']:.4f}  (peak at w = {r['weighted_nominal_gain_frequency_rad_s']:.2g})",
             f"{'nominal slowest pole / min damping':44s} {r['nominal_slowest_real']:6.3f}/"
             f"{r['nominal_min_damping']:5.3f}  paper < -0.65 / > 0.7"]
    for key in ("draws_modal_box", "draws_rs_box", "draws_unit_box"):
        d = r[key]
        lines.append(f"{key:24s} box {d['box']:.4f}: {d['draws']} draws, {d['violations']} violations, "
                     f"max Re {d['max_real']:.3f}, min zeta {d['min_damping']:.3f}")
    for key in ("rs_worst_pole_distance", "modal_worst_pole_distance"):
        if key in r:
            lines.append(f"{key}: {r[key]:.2e} (pole of the closed loop with the worst delta, to the boundary point)")
    if "flights_skipped" in r:
        lines.append(f"nonlinear flights of the critical delta: skipped, {r['flights_skipped']}")
    for key in ("flight_rs_0.9", "flight_rs_1.1"):
        if key in r:
            f = r[key]
            lines.append(f"nonlinear flight, critical delta x{key[-3:]}: diverged={f['diverged']}, attitude peak "
                         f"1-3 s {f['att_peak_1_3s_rad']:.3g} rad, last 2 s {f['att_peak_last2s_rad']:.3g} rad "
                         f"-> {'growing' if f['growing'] else 'decaying'}")
    lines.append("the weighted channel W_e S_d W_d peaks at DC, where W_e is 1/eps and the integral action makes "
                 "S_d -> G/(GK) = 1/K independent of m and tau: its worst case equals its nominal value by "
                 "construction; the unweighted d->e peaks inside the bandwidth, where m and tau act "
                 "(docs/design.md)")
    lines.append(f"analysis time {r['seconds']:.1f} s")
    return "\n".join(lines)


def plot_analysis(r: dict, out: Path) -> list[Path]:
    """μ vs frequency (jω), μ along the sector boundary, worst-case gain vs frequency."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = r["_curves"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    w = np.maximum(c["rs_w"], 1e-3)
    ax[0].semilogx(w, c["rs_up"], ".-", ms=2, label="upper (D-G)")
    m = c["rs_lo"] > 0
    ax[0].semilogx(w[m], c["rs_lo"][m], "rx", label="lower")
    if r.get("rs_mu_infinity"):
        ax[0].axhline(r["rs_mu_infinity"], color="k", ls=":", lw=0.8,
                      label=f"μ at s = ∞: {r['rs_mu_infinity']:.3f} (a parameter reaches 0)")
    ax[0].set(xlabel="ω (rad/s), s = jω", ylabel="μ (upper and lower bound)",
              title=f"robust stability: μ on the jω axis, margin {r['rs_margin']:.3f}")
    s = c["md_s"]
    ax[1].semilogx(np.abs(s), c["md_up"], ".-", ms=2, label="upper (D-G)")
    m = c["md_lo"] > 0
    ax[1].semilogx(np.abs(s)[m], c["md_lo"][m], "rx", label="lower")
    ax[1].set(xlabel="|s| (rad/s) along the sector boundary", ylabel="μ (upper and lower bound)",
              title=f"modal: μ on the boundary of Re < −0.6, ζ > 0.55, margin {r['modal_margin']:.3f}")
    w_wc = np.maximum(c["wc_w"], 1e-4)
    ax[2].semilogx(w_wc, c["wc_up"], ".-", ms=4, label="worst case over the box (upper bound)")
    ax[2].semilogx(w_wc, c["wc_nom"], "--", label="nominal")
    for key, ls, what in (("nominal_gain", ":", "nominal"), ("worst_case_gain", "-.", "worst case")):
        if key in r["paper"]:
            ax[2].axhline(r["paper"][key], color="k", lw=0.6, ls=ls, label=f"paper {what} {r['paper'][key]}")
    ax[2].set(xlabel="ω (rad/s)", ylabel="|d → e| (m per N)", title="thrust loop: unweighted disturbance gain")
    for a, where in zip(ax, ("upper left", "upper left", "center left")):   # where no curve runs
        a.grid(True, which="both", alpha=0.3)
        a.legend(loc=where, fontsize=8)
    fig.tight_layout()
    path = out / "mu_analysis.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
