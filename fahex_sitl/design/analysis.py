"""Analysis of a designed loop and of the whole cascade (paper Sect. 4.2; docs/design.md).

Per loop (on its idealised design plant): the sensitivity functions of Fig. 9, closed-loop poles and damping,
loop-at-a-time gain/phase margins at the plant input, and the −3 dB tracking bandwidth.

Whole cascade: guidance around the *real* inner loops, with first-order motors (20 ms, the vehicle file) and every
controller discretised at the control rate (ZOH on the plant, the controllers' own discrete matrices), linearised at
hover — the check that the time-scale separation of Sect. 3.3 holds, which no single-loop analysis shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .loops import GeneralizedPlant
from .lti import StateSpace

__all__ = ["LoopClosure", "close_loop", "sensitivities", "bandwidth", "bandwidth_t", "lateral_wiring", "loop_margins", "damping",
           "CascadeModes", "cascade_modes", "controller_maps", "hover_plant", "LOOP_NAMES"]


@dataclass(frozen=True)
class LoopClosure:
    """Plant G with controller K, inputs ``[r, d, n]``, outputs ``[e = r − y, y, u, ȳ₁]`` (unweighted)."""

    sys: StateSpace
    ny: int
    nu: int

    def block(self, inp: str, out: str) -> StateSpace:
        ny, nu = self.ny, self.nu
        ins = {"r": range(0, ny), "d": range(ny, ny + nu), "n": range(ny + nu, 2 * ny + nu)}[inp]
        outs = {"e": range(0, ny), "y": range(ny, 2 * ny), "u": range(2 * ny, 2 * ny + nu),
                "ebar": range(2 * ny + nu, 3 * ny + nu)}[out]
        return self.sys.subsystem(list(ins), list(outs))


def close_loop(gp: GeneralizedPlant, K: StateSpace) -> LoopClosure:
    """Close the design plant of ``gp`` with ``K`` (measurement ``ȳ = [r − y − W_n n, ẏ]``, input ``u + W_d d``)."""
    g = gp.plant
    loop = gp.loop
    ny, nu = len(loop.outputs), len(loop.inputs)
    cy, cv = g.C[:ny], g.C[ny:]
    wd = np.diag(loop.Wd)
    wn = loop.Wn
    npx, nk = g.nx, K.nx
    dk1, dk2 = K.D[:, :ny], K.D[:, ny:]
    bk1, bk2 = K.B[:, :ny], K.B[:, ny:]
    # u = Ck xk + Dk1 (r - Cy xp - wn n) + Dk2 Cv xp
    u_x = np.hstack([-dk1 @ cy + dk2 @ cv, K.C])
    u_w = np.hstack([dk1, np.zeros((nu, nu)), -wn * dk1])
    a = np.zeros((npx + nk, npx + nk))
    b = np.zeros((npx + nk, 2 * ny + nu))
    a[:npx] = g.B @ u_x
    a[:npx, :npx] += g.A
    b[:npx] = g.B @ u_w
    b[:npx, ny:ny + nu] += g.B @ wd
    a[npx:, :npx] = -bk1 @ cy + bk2 @ cv
    a[npx:, npx:] = K.A
    b[npx:, :ny] = bk1
    b[npx:, ny + nu:] = -wn * bk1
    c = np.zeros((3 * ny + nu, npx + nk))
    d = np.zeros((3 * ny + nu, 2 * ny + nu))
    c[0:ny, :npx] = -cy
    d[0:ny, 0:ny] = np.eye(ny)
    c[ny:2 * ny, :npx] = cy
    c[2 * ny:2 * ny + nu] = u_x
    d[2 * ny:2 * ny + nu] = u_w
    c[2 * ny + nu:, :npx] = -cy
    d[2 * ny + nu:, 0:ny] = np.eye(ny)
    d[2 * ny + nu:, ny + nu:] = -wn * np.eye(ny)
    return LoopClosure(StateSpace(a, b, c, d), ny, nu)


def sensitivities(cl: LoopClosure, w: np.ndarray, axis: int = 0) -> dict[str, np.ndarray]:
    """|S|, |KS|, |S_d|, |S_n| (Fig. 9) on ``w`` for output ``axis``: S = ȳ₁/r, KS = u/r (first input),
    S_d = ȳ₁/d (first input), S_n = ȳ₁/n (all unweighted)."""
    out = {}
    for name, (i, o) in {"S": ("r", "ebar"), "KS": ("r", "u"), "Sd": ("d", "ebar"), "Sn": ("n", "ebar")}.items():
        h = cl.block(i, o).freqresp(w)
        if o == "u":
            out[name] = np.abs(h[:, :, axis]).max(axis=1)
        elif i == "d":
            out[name] = np.abs(h[:, axis, :]).max(axis=1)
        else:
            out[name] = np.abs(h[:, axis, axis])
    return out


def _crossing(sys: StateSpace, axis: int, level: float, rising: bool) -> float:
    w = np.logspace(-4, 3, 4000)
    mag = np.abs(sys.freqresp(w)[:, axis, axis])
    hit = np.where(mag >= level)[0] if rising else np.where(mag < level)[0]
    if hit.size == 0 or hit[0] == 0:
        return float("inf") if hit.size == 0 else float(w[0])
    lo, hi = np.log(w[hit[0] - 1]), np.log(w[hit[0]])
    for _ in range(60):  # bisection on log-frequency
        mid = 0.5 * (lo + hi)
        m = np.abs(sys.freqresp([np.exp(mid)])[0, axis, axis])
        if (m >= level) == rising:
            hi = mid
        else:
            lo = mid
    return float(np.exp(0.5 * (lo + hi)))


def bandwidth(cl: LoopClosure, axis: int = 0) -> float:
    """Tracking bandwidth ω_B (rad/s): where the sensitivity ``|S(jω)|`` (r → r − y) first rises through −3 dB
    (Skogestad & Postlethwaite's definition; the top-left plot of the paper's Fig. 9, "−3 dB, ω = 1.25 rad/s")."""
    return _crossing(cl.block("r", "e"), axis, 1.0 / np.sqrt(2.0), rising=True)


def bandwidth_t(cl: LoopClosure, axis: int = 0) -> float:
    """Bandwidth ω_BT (rad/s) of the complementary sensitivity ``|T(jω)|`` (r → y): first drop below −3 dB."""
    return _crossing(cl.block("r", "y"), axis, 1.0 / np.sqrt(2.0), rising=False)


def loop_margins(gp: GeneralizedPlant, K: StateSpace) -> list[dict]:
    """Loop-at-a-time gain and phase margins at the plant input (each control broken, the others closed)."""
    import control  # design-time

    g = gp.plant
    ny = len(gp.loop.outputs)
    nu = g.nu
    m_c = np.vstack([-g.C[:ny], g.C[ny:]])  # measurement as seen by K with r = n = 0
    # open loop H: u_in -> u_out = K [−y; ẏ]; state [xp; xk]
    a = np.block([[g.A, np.zeros((g.nx, K.nx))], [K.B @ m_c, K.A]])
    b = np.vstack([g.B, np.zeros((K.nx, nu))])
    c = np.hstack([K.D @ m_c, K.C])
    res = []
    for i in range(nu):
        p = np.eye(nu)
        p[i, i] = 0.0
        acl = a + b @ p @ c
        li = control.ss(acl, -b[:, [i]], c[[i], :], 0.0)
        gm, pm, wg, wp = control.stability_margins(li)[:4]
        res.append({"input": gp.loop.inputs[i], "gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm)
                    and gm > 0 else float("inf"), "phase_margin_deg": float(pm), "crossover_rad_s": float(wp)})
    return res


def damping(poles: np.ndarray) -> np.ndarray:
    """Damping ratio ζ = −Re λ / |λ| of continuous poles."""
    p = np.asarray(poles)
    mag = np.abs(p)
    return np.where(mag > 0, -p.real / np.where(mag > 0, mag, 1.0), 1.0)


@dataclass(frozen=True)
class CascadeModes:
    """Closed-loop modes of the linearised, discretised cascade, as continuous equivalents ``s = ln(z)/dt``."""

    poles: np.ndarray
    spectral_radius: float
    lateral_mode: str

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def slowest_real(self) -> float:
        return float(np.max(self.poles.real))

    @property
    def min_damping(self) -> float:
        return float(np.min(damping(self.poles)))


def lateral_wiring(u_gui: np.ndarray, lateral_mode: str, mass: float, g: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How the guidance outputs reach the allocation and the roll/pitch loop, linearised at hover.

    ``u_gui`` (4, n): the guidance outputs [F_x, F_y, φ_ref, θ_ref] as linear maps of a closed-loop state whose
    first 12 entries are the rigid-body states ``[ξ, v, μ, Ω]``. Returns the lateral force maps ``fx``, ``fy`` (n,)
    and the roll/pitch controller's input map ``[φ_ref − φ, θ_ref − θ, p, q]`` (4, n). ``'paper'``: forces to the
    allocation and angle references to the inner loop (Fig. 2); ``'force_first'``: the runtime's small-signal split,
    the whole lateral acceleration as force, level references.
    """
    n = u_gui.shape[1]
    if lateral_mode == "paper":
        fx, fy, phi_r, theta_r = u_gui[0], u_gui[1], u_gui[2], u_gui[3]
    elif lateral_mode == "force_first":
        fx = u_gui[0] - mass * g * u_gui[3]
        fy = u_gui[1] + mass * g * u_gui[2]
        phi_r = theta_r = np.zeros(n)
    else:
        raise ValueError(f"lateral_mode must be 'force_first' or 'paper', got {lateral_mode!r}")
    e_rp = np.zeros((4, n))
    e_rp[0] = phi_r
    e_rp[0, 6] -= 1.0
    e_rp[1] = theta_r
    e_rp[1, 7] -= 1.0
    e_rp[2, 9] = 1.0
    e_rp[3, 10] = 1.0
    return fx, fy, e_rp


LOOP_NAMES = ("thrust", "guidance", "rollpitch", "yaw")


def controller_maps(mats: dict, n_all: int, mass: float, g: float, lateral_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """The four controllers around the hover cascade as linear maps of ``x = [x12, f6, x_c]`` (references zero).

    ``mats[name] = (A, B, C, D)``: a loop's controller, continuous or discrete; ``x_c`` stacks their states in the
    order of :data:`LOOP_NAMES`. The errors are those of the runtime (position errors −x, rates +ẋ, in the signal
    order of ``control/artifact.py`` ``CASCADE_SIGNALS``). Returns the commanded wrench
    ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (6, n_all) and the controller state equations (n_c, n_all): ``ẋ_c`` (or
    ``x_c[k+1]``) ``= ctrl @ x``.
    """
    orders = [mats[n][0].shape[0] for n in LOOP_NAMES]
    offs = np.cumsum([0] + orders)

    def e_rows(idx_sign):
        e = np.zeros((len(idx_sign), n_all))
        for r, (i, sgn) in enumerate(idx_sign):
            e[r, i] = sgn
        return e

    e_maps = {"thrust": e_rows([(2, -1.0), (5, 1.0)]),
              "guidance": e_rows([(0, -1.0), (1, -1.0), (3, 1.0), (4, 1.0)]),
              "yaw": e_rows([(8, -1.0), (11, 1.0)])}

    def out_map(name):
        _, _, c, d = mats[name]
        k = LOOP_NAMES.index(name)
        u = d @ e_maps[name]
        u[:, 18 + offs[k]:18 + offs[k + 1]] += c
        return u

    u_thr = out_map("thrust")
    u_gui = out_map("guidance")
    fx, fy, e_maps["rollpitch"] = lateral_wiring(u_gui, lateral_mode, mass, g)
    u_rp = out_map("rollpitch")
    u_yaw = out_map("yaw")
    w_cmd = np.vstack([fx, fy, u_thr[0], u_rp[0], u_rp[1], u_yaw[0]])
    ctrl = np.zeros((offs[-1], n_all))
    for k, name in enumerate(LOOP_NAMES):
        a, b, _, _ = mats[name]
        r0, r1 = offs[k], offs[k + 1]
        ctrl[r0:r1] = b @ e_maps[name]
        ctrl[r0:r1, 18 + r0:18 + r1] += a
    return w_cmd, ctrl


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a * dt
    big[:n, n:] = b * dt
    e = expm(big)
    return e[:n, :n], e[:n, n:]


def hover_plant(vehicle, *, time_constants: np.ndarray | None = None, mass_scale: float = 1.0,
                inertia_scale=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, ...]:
    """The hover model both cascade checks start from, possibly perturbed as in the μ-analysis cross-checks.

    Returns ``(a12, b12)`` of Eqs. (13)-(15) for the scaled mass and inertia, the effectiveness matrix ``M`` (of the
    nominal geometry), ``M⁻¹`` and the rotors' time constants.
    """
    from ..model.geometry import effectiveness_matrix
    from ..model.linearize import analytic_hover_model

    v = vehicle.replace(mass=vehicle.mass * mass_scale,
                        inertia=tuple(np.asarray(vehicle.inertia, float) * np.asarray(inertia_scale, float)))
    a12, b12 = analytic_hover_model(v)
    mm = effectiveness_matrix(vehicle)
    tau = np.asarray(vehicle.rotors.time_constant if time_constants is None else time_constants, dtype=float)
    return a12, b12, mm, np.linalg.inv(mm), tau


def cascade_modes(vehicle, artifacts: dict, *, lateral_mode: str = "paper",
                  time_constants: np.ndarray | None = None, mass_scale: float = 1.0,
                  inertia_scale=(1.0, 1.0, 1.0)) -> CascadeModes:
    """Linearised closed loop of the whole cascade at hover: 12-state rigid body (Eq. 8) + six first-order rotor
    thrusts + the four discrete controllers, sampled at the controllers' ``dt``.

    ``lateral_mode='paper'``: guidance outputs F_x, F_y to the allocation and φ_ref, θ_ref to the inner loop (Fig. 2).
    ``'force_first'``: the runtime's small-signal behaviour, where the whole lateral demand goes to force.
    The plant may differ from the nominal one (``time_constants``, ``mass_scale``, ``inertia_scale``), as in the
    μ-analysis cross-checks.
    """
    a12, b12, mmat, minv, tau = hover_plant(vehicle, time_constants=time_constants, mass_scale=mass_scale,
                                            inertia_scale=inertia_scale)
    # plant with actuators: x = [x12, f6]; f' = (f_cmd - f)/tau; wrench = M f; f_cmd = M^-1 w_cmd
    a = np.zeros((18, 18))
    a[:12, :12] = a12
    a[:12, 12:] = b12 @ mmat
    a[12:, 12:] = -np.diag(1.0 / tau)
    b = np.zeros((18, 6))
    b[12:, :] = np.diag(1.0 / tau) @ minv
    dt = artifacts["thrust"].dt
    phi, gam = _zoh(a, b, dt)
    # the controllers keep their model of the mass (nominal)
    mats = {n: (artifacts[n].A, artifacts[n].B, artifacts[n].C, artifacts[n].D) for n in LOOP_NAMES}
    nc = sum(artifacts[n].A.shape[0] for n in LOOP_NAMES)
    w_cmd, ctrl = controller_maps(mats, 18 + nc, vehicle.mass, vehicle.gravity, lateral_mode)
    big = np.zeros((18 + nc, 18 + nc))
    big[:18, :18] = phi
    big[:18] += gam @ w_cmd
    big[18:] += ctrl
    z = np.linalg.eigvals(big)
    s = np.log(z.astype(complex)) / dt
    return CascadeModes(s, float(np.max(np.abs(z))), lateral_mode)
