"""``fahex-sitl design``: the four loops of the paper, full order (Riccati reference) and reduced order
(structured H∞), analysed, discretised and written as controller artifacts (docs/design.md).

Criterion (stated once, used for both designs): γ = max over the four channels of Eq. (12) of their H∞ norms,
on the same generalized plant P(s) of Eq. (11). The full-order controller minimises the joint norm ‖T_wz‖∞ (the
classical problem); its γ is evaluated on this criterion. The reduced-order controller minimises the criterion
directly (:func:`fahex_sitl.design.structured.hinfstruct`, epigraph SQP), one controller per independent axis when
the loop file says ``decoupled``, with the loop file's hard pole regions on the nominal plant (with and without the
rotor lag) and on the vertices and samples of its parameter box (multi-model).

Secondary objective. The max-of-channels optimum is flat in the channels that are not active: the solver may stop
with the disturbance channel d→z₁ at γ although a controller with the same γ rejects disturbances far better (the
full-order controller makes it 10⁻⁵, the paper's thrust design 0.018). After the minimax, the d→z₁ channel is
weighted ``refine_weight`` (10) times γ/‖T_d‖ and the problem re-solved from the optimum; a result is kept only if the unweighted criterion grows by less than ``refine_tol`` (0.5 %) and ‖T_d‖ drops by at
least 10 %. This is the lexicographic refinement that hard/soft goals give in MATLAB's systune.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.artifact import CASCADE_SIGNALS, CONTROLLERS_DIR, dump_controller
from ..model.linearize import INPUT_NAMES, linearize
from ..model.vehicle import VehicleConfig
from .analysis import bandwidth, bandwidth_t, close_loop, damping, loop_margins
from .fullorder import hinfsyn_full
from .loops import (LOOP_ORDER, GeneralizedPlant, LoopDefinition, PoleSpec, assemble_axes, build_generalized_plant,
                    default_loops, split_axes)
from .lti import StateSpace
from .pool import map_in_order, n_workers
from .structured import Model, PoleRegion, SolverOptions, TunableSS, evaluate, hinfstruct

__all__ = ["LoopDesign", "design_loop", "design_cascade", "discretise", "antiwindup_gain", "write_artifacts",
           "CHANNEL_NAMES"]

CHANNEL_NAMES = ("r->z1", "d->z1", "n->z1", "r->z2")


@dataclass
class LoopDesign:
    """Everything known about one designed loop."""

    loop: LoopDefinition
    gp: GeneralizedPlant
    K: StateSpace
    K_full: StateSpace
    gamma: float
    gamma_full: float
    gamma_joint_full: float
    norms: dict
    norms_full: dict
    peak_frequencies: dict
    poles: np.ndarray
    poles_full: np.ndarray
    margins: list
    bandwidth_rad_s: float
    bandwidth_full_rad_s: float
    bandwidth_t_rad_s: float
    seconds: float
    starts: int
    refined: list = field(default_factory=list)
    axes: list = field(default_factory=list)  # AxisSynthesis of each axis

    def record(self) -> dict:
        """The design record stored in the artifact (plain numbers)."""
        def cplx(p):
            return [[float(z.real), float(z.imag)] for z in sorted(p, key=lambda z: (z.real, z.imag))]

        return {
            "order": int(self.K.nx), "full_order": int(self.K_full.nx), "gamma": float(self.gamma),
            "gamma_full": float(self.gamma_full), "gamma_joint_full": float(self.gamma_joint_full),
            "criterion": "max of the Eq. (12) channel H-infinity norms on P(s) of Eq. (11)",
            "channel_norms": {k: float(v) for k, v in self.norms.items()},
            "channel_norms_full": {k: float(v) for k, v in self.norms_full.items()},
            "peak_frequencies_rad_s": {k: float(v) for k, v in self.peak_frequencies.items()},
            "closed_loop_poles": cplx(self.poles),
            "min_damping": float(np.min(damping(self.poles))) if self.poles.size else 1.0,
            "slowest_pole_real": float(np.max(self.poles.real)) if self.poles.size else 0.0,
            "margins": self.margins, "bandwidth_rad_s": float(self.bandwidth_rad_s),
            "bandwidth_definition": "|S| rises through -3 dB (Fig. 9 top left)",
            "bandwidth_full_rad_s": float(self.bandwidth_full_rad_s),
            "bandwidth_t_rad_s": float(self.bandwidth_t_rad_s), "seconds": float(self.seconds),
            "starts": int(self.starts), "seed": int(self.loop.synthesis.seed),
            "decoupled": bool(self.loop.controller.decoupled),
            "axes": {a.name: a.summary() for a in self.axes},
            "refined_channels": list(self.refined),
            "templates": {"We": [dataclasses.asdict(w) for w in self.loop.We], "Wu": list(self.loop.Wu),
                          "Wd": list(self.loop.Wd), "Wn": float(self.loop.Wn)},
        }


@dataclass
class AxisSynthesis:
    """The structured synthesis of one axis (or of a whole loop that is not split): the local optima it found."""

    name: str
    K: StateSpace
    gamma: float
    starts: list  # StartRecord of every start, in start order
    refined: list
    seconds: float = 0.0
    mirror_of: str | None = None  # designed as this axis with the controls' signs flipped (see mirror_of())
    signs: list | None = None

    @property
    def gammas(self) -> np.ndarray:
        """Final γ of every start that stabilised."""
        g = np.array([r.gamma for r in self.starts], float)
        return g[np.isfinite(g)]

    def summary(self, tol: float = 0.005) -> dict:
        g = self.gammas
        best = float(g.min()) if g.size else float("inf")
        extra = {} if self.mirror_of is None else {"mirror_of": self.mirror_of, "signs": self.signs}
        return {**extra, "starts": len(self.starts), "gamma_best": best,
                "gamma_spread": float((g.max() - best) / best) if g.size else float("inf"),
                "starts_at_best": int(np.sum(g <= best * (1.0 + tol))),
                "gamma_starts": [float(r.gamma) for r in self.starts],
                "seconds_starts": [round(float(r.seconds), 3) for r in self.starts],
                "iterations_starts": [int(r.iterations) for r in self.starts], "seconds": float(self.seconds)}


def reduced_start(gp: GeneralizedPlant, order: int, channels) -> StateSpace | None:
    """A deterministic starting point: the full-order H∞ controller of ``gp`` reduced to ``order`` states
    (balanced truncation with matched DC gain, python-control ``balred``), if it stabilises."""
    import control  # lazy: design toolkit only

    try:
        full = hinfsyn_full(gp.P, gp.n_meas, gp.n_ctrl, channels=channels)
        kf = control.ss(full.K.A, full.K.B, full.K.C, full.K.D)
        kr = control.balred(kf, order, method="matchdc") if order < full.K.nx else kf
    except Exception:  # noqa: BLE001 - any failure only means: no deterministic start
        return None
    K = StateSpace(np.asarray(kr.A), np.asarray(kr.B), np.asarray(kr.C), np.asarray(kr.D))
    g, _, _ = evaluate(gp.P, K, channels)
    return K if np.isfinite(g) else None


def pole_region(ps: PoleSpec | None) -> PoleRegion | None:
    """The solver's region for a loop file's ``poles`` entry."""
    if ps is None:
        return None
    return PoleRegion(ps.min_decay, ps.min_damping, np.inf if ps.max_frequency is None else ps.max_frequency)


def _variant(vehicle: VehicleConfig, name: str, scale: float) -> VehicleConfig:
    if name == "m":
        return vehicle.replace(mass=vehicle.mass * scale)
    if name == "tau":
        return vehicle.replace(rotors=dataclasses.replace(
            vehicle.rotors, time_constant=tuple(t * scale for t in vehicle.rotors.time_constant)))
    inertia = list(vehicle.inertia)
    inertia["Ixx Iyy Izz".split().index(name)] *= scale
    return vehicle.replace(inertia=tuple(inertia))


def robust_models(loop: LoopDefinition, vehicle: VehicleConfig | None) -> list[Model]:
    """The further plants of a loop's multi-model design: the nominal loop with its actuators (region ``poles``),
    and every vertex and sample of the ``robust`` box (region ``robust.poles``), with actuators."""
    if vehicle is None or (loop.poles is None and loop.robust is None):
        return []
    a0, b0 = linearize(vehicle)
    tau0 = float(np.mean(vehicle.rotors.time_constant))
    models = []
    if loop.poles is not None:
        gpa = build_generalized_plant(loop, a0, b0, actuator_tau=tau0)
        models.append(Model(gpa.P, poles=pole_region(loop.poles), name="nominal, actuators"))
    rs = loop.robust
    if rs is None:
        return models
    ref = build_generalized_plant(loop, a0, b0).P
    lagged = any(n in INPUT_NAMES for n in loop.inputs)
    names = []
    for n in rs.parameters:  # keep the parameters that change this loop
        if n == "tau":
            if lagged:
                names.append(n)
            continue
        a1, b1 = linearize(_variant(vehicle, n, 1.0 + rs.box))
        p1 = build_generalized_plant(loop, a1, b1).P
        if not (np.allclose(p1.A, ref.A, rtol=1e-9, atol=1e-12) and np.allclose(p1.B, ref.B, rtol=1e-9, atol=1e-12)):
            names.append(n)
    if not names:
        return models
    rng = np.random.default_rng(rs.seed)
    points = [np.array(v, float) for v in itertools.product((-1.0, 1.0), repeat=len(names))]
    points += list(rng.uniform(-1.0, 1.0, size=(rs.samples, len(names))))
    region = pole_region(rs.poles)
    for delta in points:
        v = vehicle
        for n, dl in zip(names, delta):
            v = _variant(v, n, 1.0 + rs.box * dl)
        a1, b1 = linearize(v)
        gp1 = build_generalized_plant(loop, a1, b1, actuator_tau=float(np.mean(v.rotors.time_constant)))
        label = ", ".join(f"{n} {100 * rs.box * dl:+.0f} %" for n, dl in zip(names, delta))
        models.append(Model(gp1.P, poles=region, name=label))
    return models


def synthesise(loop: LoopDefinition, a: np.ndarray, b: np.ndarray, *, vehicle: VehicleConfig | None = None,
               refine_tol: float = 0.005, refine_weight: float = 10.0, refine_rounds: int = 1,
               max_time: float | None = None) -> AxisSynthesis:
    """Structured H∞ synthesis of one (undivided) loop: the reduced full-order controller and ``starts`` seeded
    random points, each descended to a local optimum; the best by value; then the secondary objective.

    With ``vehicle``, the loop's ``poles`` and ``robust`` entries become hard constraints over several plants
    (:func:`robust_models`)."""
    t0 = time.perf_counter()
    gp = build_generalized_plant(loop, a, b, source=f"loop {loop.name}")
    models = robust_models(loop, vehicle)
    region = pole_region(loop.poles)
    channels = [gp.channels[c] for c in CHANNEL_NAMES]  # the criterion: Eq. (12)
    extra = [gp.channels[c] for c in gp.channels if c not in CHANNEL_NAMES]  # design requirements beyond it
    structure = TunableSS(loop.controller.order, gp.n_meas, gp.n_ctrl)
    opts = SolverOptions(max_iter=loop.synthesis.max_iter, rtol=loop.synthesis.tol, min_decay=loop.synthesis.min_decay,
                         max_time=max_time)
    # starts: the reduced full-order controller, seeded perturbations of it (each parameter scaled by
    # exp(N(0, 0.5²)) and shifted by N(0, 0.1²)), then seeded random points; the counts depend only on the file
    theta0 = []
    k0 = reduced_start(gp, loop.controller.order, channels + extra)
    n_pert = (loop.synthesis.starts + 1) // 2 if k0 is not None else 0
    if k0 is not None:
        th = structure.theta_from(k0)
        rng = np.random.default_rng([loop.synthesis.seed, 1])
        theta0 = [th] + [th * np.exp(0.5 * rng.standard_normal(th.size)) + 0.1 * rng.standard_normal(th.size)
                         for _ in range(n_pert)]
    res = hinfstruct(gp.P, structure, channels + extra, n_starts=loop.synthesis.starts + 1,
                     seed=loop.synthesis.seed, theta0=theta0 or None, options=opts, poles=region, models=models)
    if not res.success:
        raise RuntimeError(f"loop {loop.name}: no stabilising controller of order {loop.controller.order} found")
    n4 = len(channels)

    def score(K):
        _, nn, ww = evaluate(gp.P, K, channels + extra)
        return float(np.max(nn[:n4])), float(np.max(nn)), nn

    best_gamma, best_all, best_norms = score(res.K)
    best_k, best_theta = res.K, res.theta
    refined = []
    # secondary objective: pull the disturbance channel down without raising the criterion (module docstring)
    i = CHANNEL_NAMES.index("d->z1")
    for _round in range(refine_rounds):
        if not best_norms[i] > 0.0:
            break
        p2 = _scale_channel(gp, i, refine_weight * best_all / best_norms[i])
        r2 = hinfstruct(p2, structure, channels + extra, n_starts=1, seed=loop.synthesis.seed + 1 + _round,
                        theta0=[best_theta], options=opts, poles=region, models=models)
        if not r2.success:
            break
        g2, all2, n2 = score(r2.K)
        if g2 <= best_gamma * (1.0 + refine_tol) and all2 <= best_all * (1.0 + refine_tol) \
                and n2[i] < 0.9 * best_norms[i]:
            best_k, best_theta, best_gamma, best_all, best_norms = r2.K, r2.theta, g2, all2, n2
            refined.append(f"d->z1 x{refine_weight:g}")
        else:
            break
    return AxisSynthesis(loop.name, best_k, best_all, list(res.starts), refined, time.perf_counter() - t0)


def loop_axes(loop: LoopDefinition, a: np.ndarray, b: np.ndarray) -> list | None:
    """The independent axes of a ``decoupled`` loop (:func:`split_axes`), or None for one undivided design."""
    return split_axes(loop, a, b, source=f"loop {loop.name}") if loop.controller.decoupled else None


def full_order(loop: LoopDefinition, a: np.ndarray, b: np.ndarray):
    """The full-order reference of a loop (:func:`hinfsyn_full` on its Eq. (11) plant)."""
    gp = build_generalized_plant(loop, a, b, source=f"loop {loop.name}")
    return hinfsyn_full(gp.P, gp.n_meas, gp.n_ctrl, channels=[gp.channels[c] for c in CHANNEL_NAMES])


def design_loop(loop: LoopDefinition, a: np.ndarray, b: np.ndarray, *, vehicle: VehicleConfig | None = None,
                progress=None, max_time: float | None = None, parts: list | None = None, full=None,
                **kw) -> LoopDesign:
    """Design one loop: full-order reference, structured reduced-order controller (one per independent axis when
    ``controller.decoupled``), refinement, analysis. ``parts``: the axes' syntheses, if already done."""
    t0 = time.perf_counter()
    gp = build_generalized_plant(loop, a, b, source=f"loop {loop.name}")
    channels = [gp.channels[c] for c in CHANNEL_NAMES]  # the criterion: Eq. (12)
    extra = [gp.channels[c] for c in gp.channels if c not in CHANNEL_NAMES]
    full = full_order(loop, a, b) if full is None else full
    axes = loop_axes(loop, a, b)
    if parts is None:
        parts = [synthesise(ax.loop if axes else loop, a, b, vehicle=vehicle, max_time=max_time, **kw)
                 for ax in (axes or [None])]
    K = assemble_axes(loop, axes, [p.K for p in parts]) if axes else parts[0].K
    _, nn, ww = evaluate(gp.P, K, channels + extra)
    gamma = float(np.max(nn[:len(channels)]))
    cl = close_loop(gp, K)
    cl_full = close_loop(gp, full.K)
    d = LoopDesign(
        loop=loop, gp=gp, K=K, K_full=full.K, gamma=gamma, gamma_full=float(full.max_channel),
        gamma_joint_full=float(full.gamma), norms=dict(zip(gp.channels, map(float, nn))),
        norms_full=dict(zip(gp.channels, map(float, _full_norms(gp, full.K, channels + extra)))),
        peak_frequencies=dict(zip(gp.channels, map(float, ww))),
        poles=cl.sys.poles(), poles_full=cl_full.sys.poles(), margins=loop_margins(gp, K),
        bandwidth_rad_s=bandwidth(cl), bandwidth_full_rad_s=bandwidth(cl_full), bandwidth_t_rad_s=bandwidth_t(cl),
        seconds=time.perf_counter() - t0 + sum(p.seconds for p in parts), starts=sum(len(p.starts) for p in parts),
        refined=[r for p in parts for r in p.refined], axes=parts)
    if progress is not None:
        progress(f"{loop.name:10s} order {K.nx} (full {full.K.nx})  gamma {d.gamma:.4f} (full {d.gamma_full:.4f}, "
                 f"{100 * (d.gamma / d.gamma_full - 1):+.1f} %)  bandwidth {d.bandwidth_rad_s:.3f} rad/s  "
                 f"{d.seconds:.1f} s (synthesis, summed over axes)")
    return d


def _synthesise_job(job):
    loop, a, b, vehicle, max_time = job
    if vehicle == "full-order":
        return full_order(loop, a, b)
    return synthesise(loop, a, b, vehicle=vehicle, max_time=max_time)


def _plants(loop: LoopDefinition, a, b, vehicle) -> list[StateSpace]:
    return [build_generalized_plant(loop, a, b).P] + [m.P for m in robust_models(loop, vehicle)]


def mirror_of(first: LoopDefinition, other: LoopDefinition, a, b, vehicle) -> np.ndarray | None:
    """Signs ``s`` (one per control input) such that ``other``'s design problem is ``first``'s with the controls
    (and the input disturbances, and their weighted outputs z₂) multiplied by ``s`` — as the guidance loop's y axis
    is its x axis with φ for −θ. Then ``diag(s) K`` solves ``other`` exactly as ``K`` solves ``first`` (every norm and
    every pole is the same), so it is designed once. None if no such signs exist."""
    if (len(first.inputs), len(first.outputs), first.controller, first.synthesis, first.We, first.Wu, first.Wd,
            first.Wn, first.Wn_rate, first.poles, first.robust) != \
            (len(other.inputs), len(other.outputs), other.controller, other.synthesis, other.We, other.Wu, other.Wd,
             other.Wn, other.Wn_rate, other.poles, other.robust):
        return None
    p1, p2 = _plants(first, a, b, vehicle), _plants(other, a, b, vehicle)
    if len(p1) != len(p2):
        return None
    ny, nu = len(first.outputs), len(first.inputs)
    for signs in itertools.product((1.0, -1.0), repeat=nu):
        s = np.array(signs)
        ok = True
        for q1, q2 in zip(p1, p2):
            cin = np.ones(q1.nu)
            cin[ny:ny + nu] = s          # d
            cin[-nu:] = s                # u
            rout = np.ones(q1.ny)
            rout[ny:ny + nu] = s         # z2 = Wu u
            B1, D1 = q1.B * cin, (q1.D * cin) * rout[:, None]
            C1 = q1.C * rout[:, None]
            if not (q1.A.shape == q2.A.shape and np.allclose(q1.A, q2.A, rtol=1e-12, atol=1e-12)
                    and np.allclose(B1, q2.B, rtol=1e-12, atol=1e-12) and np.allclose(C1, q2.C, rtol=1e-12, atol=1e-12)
                    and np.allclose(D1, q2.D, rtol=1e-12, atol=1e-12)):
                ok = False
                break
        if ok:
            return s
    return None


def _full_norms(gp: GeneralizedPlant, K: StateSpace, channels) -> np.ndarray:
    return evaluate(gp.P, K, channels)[1]


def _scale_channel(gp: GeneralizedPlant, i: int, scale: float) -> StateSpace:
    """P with the inputs of channel ``i`` scaled (only valid when no other channel shares them: d and n)."""
    ins, _ = gp.channels[CHANNEL_NAMES[i]]
    shared = [c for c in gp.channels if c != CHANNEL_NAMES[i] and set(gp.channels[c][0]) & set(ins)]
    P = gp.P
    if shared:
        # channels sharing inputs (r->z1 and r->z2): scale the outputs instead
        _, outs = gp.channels[CHANNEL_NAMES[i]]
        sharing_out = [c for c in gp.channels if c != CHANNEL_NAMES[i] and set(gp.channels[c][1]) & set(outs)]
        if sharing_out:
            return P
        c = P.C.copy()
        dd = P.D.copy()
        c[list(outs)] *= scale
        dd[list(outs)] *= scale
        return StateSpace(P.A, P.B, c, dd)
    b = P.B.copy()
    dd = P.D.copy()
    b[:, list(ins)] *= scale
    dd[:, list(ins)] *= scale
    return StateSpace(P.A, b, P.C, dd)


def discretise(K: StateSpace, dt: float) -> tuple[np.ndarray, ...]:
    """Tustin (bilinear) discretisation ``x[k+1] = A x + B e, u = C x + D e`` at sample time ``dt``."""
    from scipy.signal import cont2discrete

    if K.nx == 0:
        return np.zeros((0, 0)), np.zeros((0, K.nu)), np.zeros((K.ny, 0)), K.D.copy()
    ad, bd, cd, dd, _ = cont2discrete((K.A, K.B, K.C, K.D), dt, method="bilinear")
    return ad, bd, cd, dd


def antiwindup_gain(ad: np.ndarray, cd: np.ndarray) -> np.ndarray:
    """Observer-form anti-windup gain L (n × n_out) making ``A − L C`` strongly stable (discrete Riccati, dual
    of LQR with Q = I, R = I); zero where (A, C) is not detectable."""
    from scipy.linalg import solve_discrete_are

    n, no = ad.shape[0], cd.shape[0]
    if n == 0:
        return np.zeros((0, no))
    try:
        p = solve_discrete_are(ad.T, cd.T, np.eye(n), np.eye(no))
        gain = ad @ p @ cd.T @ np.linalg.inv(cd @ p @ cd.T + np.eye(no))
        if np.max(np.abs(np.linalg.eigvals(ad - gain @ cd))) < 1.0:
            return gain
    except (np.linalg.LinAlgError, ValueError):
        pass
    return np.zeros((n, no))


def design_cascade(vehicle: VehicleConfig, loops: dict[str, LoopDefinition] | None = None, *,
                   progress=None, max_time: float | None = None, workers: int | None = None,
                   bar=None) -> dict[str, LoopDesign]:
    """Design the four loops on the hover linearisation of ``vehicle`` (our own model, Eq. 8).

    The syntheses of the loops' axes are independent pure functions of (loop file, vehicle): they run in
    ``workers`` processes (default: one per core, at most 2 here), and the results, gathered in loop order, do
    not depend on which worker ran what. ``bar``: a progress bar (``total`` and ``update()``, as tqdm's) advanced
    after each axis.
    """
    a, b = linearize(vehicle)
    loops = loops or default_loops()
    jobs, owner, mirrors = [], [], {}  # mirrors: index in ``owner`` -> (index of the job it mirrors, signs)
    for name in LOOP_ORDER:
        axes = loop_axes(loops[name], a, b)
        first = None
        for ax in axes or [None]:
            sub = ax.loop if axes else loops[name]
            s = mirror_of(first, sub, a, b, vehicle) if first is not None else None
            if s is not None:
                mirrors[len(owner)] = (first_job, s, sub.name)
            else:
                jobs.append((sub, a, b, vehicle, max_time))
            owner.append(name)
            if first is None:
                first, first_job = sub, len(jobs) - 1
    n_axes_jobs = len(jobs)
    jobs += [(loops[name], a, b, "full-order", None) for name in LOOP_ORDER]  # the references, in the same pool
    workers = n_workers(workers, len(jobs))
    import control  # noqa: F401 - imported once here, before the workers fork, not once per worker (about 1.5 s)

    if bar is not None:
        bar.total = len(jobs)
        bar.refresh()

    def step(_job, r) -> None:
        if bar is not None:
            bar.set_postfix_str(getattr(r, "name", "full-order references"))
            bar.update()

    results = map_in_order(_synthesise_job, jobs, workers, step)
    fulls = dict(zip(LOOP_ORDER, results[n_axes_jobs:]))
    results = results[:n_axes_jobs]
    parts, it = [], iter(results)
    for i, name in enumerate(owner):
        if i in mirrors:
            src, sgn, sub_name = results[mirrors[i][0]], mirrors[i][1], mirrors[i][2]
            k = src.K
            parts.append(dataclasses.replace(src, name=sub_name, mirror_of=src.name, signs=sgn.tolist(),
                                             K=StateSpace(k.A, k.B, sgn[:, None] * k.C, sgn[:, None] * k.D),
                                             seconds=0.0))
        else:
            parts.append(next(it))
    results = parts
    return {name: design_loop(loops[name], a, b, vehicle=vehicle, progress=progress, full=fulls[name],
                              parts=[r for r, o in zip(results, owner) if o == name]) for name in LOOP_ORDER}


def write_artifacts(vehicle: VehicleConfig, designs: dict[str, LoopDesign], out_dir: str | Path | None = None,
                    control_hz: float = 500.0) -> list[Path]:
    """Write one artifact per loop (continuous, Tustin-discretised at ``control_hz``, anti-windup gain, limits,
    design record, vehicle hash). Default directory: the shipped defaults inside the package."""
    folder = CONTROLLERS_DIR if out_dir is None else Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    dt = 1.0 / control_hz
    paths = []
    for name, d in designs.items():
        ins, outs = CASCADE_SIGNALS[name]
        if len(ins) != d.K.nu or len(outs) != d.K.ny:
            raise ValueError(f"loop {name}: controller has {d.K.nu} inputs / {d.K.ny} outputs, the runtime wires "
                             f"{len(ins)} / {len(outs)}")
        disc = discretise(d.K, dt)
        aw = antiwindup_gain(disc[0], disc[2])
        lim = d.loop.limits
        low = lim.low if lim else [-1e9] * len(outs)
        high = lim.high if lim else [1e9] * len(outs)
        rec = d.record()
        rec["antiwindup"] = "observer form, discrete Riccati gain" if np.any(aw) else "none (not detectable)"
        path = folder / f"{name}.yaml"
        dump_controller(path, loop=name, vehicle_name=vehicle.name, vehicle_hash=vehicle.hash(),
                        continuous=(d.K.A, d.K.B, d.K.C, d.K.D), discrete=disc, dt=dt, antiwindup=aw, low=low,
                        high=high, design=rec)
        paths.append(path)
    return paths
