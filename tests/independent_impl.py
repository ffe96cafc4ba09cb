"""An independent implementation of the corrected closed loop (helper, not a test).

Written from the paper (eqs 1, 10-18, 24-25) and ``shared/paper/NOTES.md`` only; it
does not import ``shiptrack``.  Diagonal ``M = diag(m11, m22, m33)`` and
``D = diag(d11, d22, d33)``, as the paper assumes.  Everything is written in scalars
in the body frame.

Plant (eq 1 with the physical Coriolis sign, NOTES):

    x' = u cos psi - v sin psi,  y' = u sin psi + v cos psi,  psi' = r
    m11 u' = tau_u + m22 v r - d11 u
    m22 v' = tau_v - m11 u r - d22 v
    m33 r' = tau_r + (m11 - m22) u v - d33 r

Control law (16), corrected (``eta_d''`` inside the ``M_eta(...)`` bracket, k2 < 0,
``k = C_f^-1 k2 = (1 + f^2) k2``), mapped to the body frame with ``tau = J^T tau_eta``.
Using ``J^T M_eta = M J^T`` and ``J^T D_eta = D J^T``:

    tau = J^T(-(1 + f^2) k2 atan f - atan e) - M J^T b + n(nu_a) + D nu_a

with ``b = C_e(-atan f - atan e) + C_f(-atan f + atan e) - eta_d''``,
``alpha = -atan f - atan e + eta_d'``, ``nu_a = J^T alpha = [ua, va, ra]`` and the
body-frame image of the earth-frame Coriolis term ``C_eta(alpha) alpha``.  That image
follows from ``eta'' = J (nu' + r S nu)`` (S the 90-degree rotation generator) and
eq (1): ``J^T C_eta(J nu) J nu = C(nu) nu - r M S nu``, i.e. with Delta = m11 - m22

    n(nu) = [Delta v r, Delta u r, -Delta u v].

Filter (12) in f form, full state: ``f' = -atan f + atan e + (1 + f^2) k2 s`` with
``s = atan e + atan f + e'``.  Output feedback, eqs (24)-(25) with the NOTES
correction: ``theta = xi + k2 e``, ``f = tan theta``,
``xi' = -C_f theta + C_f atan e + k2 (atan e + theta)``, ``xi(0) = -k2 e(0)``; it uses
no velocity.  The xi form is used for |k2| <= XI_MAX_GAIN; above that it is badly
conditioned (NOTES) and the mathematically identical f form is integrated instead.

The heading error e3 is wrapped to [-pi, pi) before it enters atan/C_e when
``wrap=True`` (NOTES "Heading"); ``wrap=False`` is the paper as printed.  In the xi
form theta uses the continuous (unwrapped) e, which is the same as shifting xi by
2 pi k2 at every wrap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

XI_MAX_GAIN = 1e3


@dataclass(frozen=True)
class SinusoidRef:
    """eta_d,i = offset_i + amplitude_i sin(omega_i t + phase_i)."""

    amplitude: tuple
    omega: tuple
    phase: tuple = (0.0, 0.0, 0.0)
    offset: tuple = (0.0, 0.0, 0.0)

    def __call__(self, t):
        out = []
        for a, w, p, o in zip(self.amplitude, self.omega, self.phase, self.offset):
            arg = w * t + p
            out.append((o + a * math.sin(arg), a * w * math.cos(arg), -a * w * w * math.sin(arg)))
        return [np.array(c) for c in zip(*out)]


@dataclass(frozen=True)
class LineRef:
    """eta_d = start + velocity t."""

    start: tuple
    velocity: tuple

    def __call__(self, t):
        p = np.array([s + v * t for s, v in zip(self.start, self.velocity)])
        return p, np.array(self.velocity, dtype=float), np.zeros(3)


def paper_ref() -> SinusoidRef:
    """Sec 4: [10 sin 0.3t, 10 cos 0.3t, 0.5 sin 0.3t]."""
    return SinusoidRef((10.0, 10.0, 0.5), (0.3, 0.3, 0.3), (0.0, math.pi / 2, 0.0))


def _wrap(a):
    # works on complex-step perturbations: the turn count comes from the real part
    return a - 2 * math.pi * math.floor((a.real + math.pi) / (2 * math.pi))


class ClosedLoop:
    """Corrected closed loop, state ``[x, y, psi, u, v, r, z1, z2, z3]``.

    ``z = f`` (f form) or ``z = xi`` (xi form, output feedback only).
    """

    def __init__(self, m, d, k2, ref, feedback="output", wrap=True):
        self.m11, self.m22, self.m33 = (float(x) for x in m)
        self.d11, self.d22, self.d33 = (float(x) for x in d)
        self.k2 = float(k2)
        self.ref = ref
        self.feedback = feedback
        self.wrap = wrap
        self.xi_form = feedback == "output" and abs(k2) <= XI_MAX_GAIN

    def initial(self, eta0, nu0):
        eta_d = self.ref(0.0)[0]
        z0 = [-self.k2 * (eta0[i] - eta_d[i]) for i in range(3)] if self.xi_form else [0.0] * 3
        return np.array(list(eta0) + list(nu0) + z0, dtype=float)

    def f_of(self, t, y):
        """The filter variable f (and theta = atan f) from the state."""
        eta_d = self.ref(t)[0]
        if self.xi_form:
            theta = [y[6 + i] + self.k2 * (y[i] - eta_d[i]) for i in range(3)]
            return [np.tan(th) for th in theta], theta
        f = [y[6 + i] for i in range(3)]
        return f, [np.arctan(fi) for fi in f]

    def rhs(self, t, y):
        m11, m22, m33 = self.m11, self.m22, self.m33
        d11, d22, d33 = self.d11, self.d22, self.d33
        k2 = self.k2
        x, yy, psi, u, v, r = y[:6]
        eta_d, eta_d1, eta_d2 = self.ref(t)
        c, s_ = np.cos(psi), np.sin(psi)
        # kinematics
        xd, yd, psid = u * c - v * s_, u * s_ + v * c, r
        # errors
        e = [x - eta_d[0], yy - eta_d[1], psi - eta_d[2]]
        if self.wrap:
            e[2] = _wrap(e[2])
        edot = [xd - eta_d1[0], yd - eta_d1[1], psid - eta_d1[2]]
        f, Af = self.f_of(t, y)
        Ae = [np.arctan(ei) for ei in e]
        Ce = [1 / (1 + ei * ei) for ei in e]
        Cf = [1 / (1 + fi * fi) for fi in f]
        # earth-frame pieces
        g = [-(1 + f[i] * f[i]) * k2 * Af[i] - Ae[i] for i in range(3)]
        b = [Ce[i] * (-Af[i] - Ae[i]) + Cf[i] * (-Af[i] + Ae[i]) - eta_d2[i] for i in range(3)]
        al = [-Af[i] - Ae[i] + eta_d1[i] for i in range(3)]
        # to body frame: J^T w = [c w1 + s w2, -s w1 + c w2, w3]
        gb = (c * g[0] + s_ * g[1], -s_ * g[0] + c * g[1], g[2])
        bb = (c * b[0] + s_ * b[1], -s_ * b[0] + c * b[1], b[2])
        ua, va, ra = c * al[0] + s_ * al[1], -s_ * al[0] + c * al[1], al[2]
        dm = m11 - m22
        tau_u = gb[0] - m11 * bb[0] + dm * va * ra + d11 * ua
        tau_v = gb[1] - m22 * bb[1] + dm * ua * ra + d22 * va
        tau_r = gb[2] - m33 * bb[2] - dm * ua * va + d33 * ra
        # plant, physical Coriolis sign
        ud = (tau_u + m22 * v * r - d11 * u) / m11
        vd = (tau_v - m11 * u * r - d22 * v) / m22
        rd = (tau_r + dm * u * v - d33 * r) / m33
        # filter
        if self.xi_form:
            zd = [-Cf[i] * Af[i] + Cf[i] * Ae[i] + k2 * (Ae[i] + Af[i]) for i in range(3)]
        else:
            sv = [Ae[i] + Af[i] + edot[i] for i in range(3)]
            zd = [-Af[i] + Ae[i] + (1 + f[i] * f[i]) * k2 * sv[i] for i in range(3)]
        return np.array([xd, yd, psid, ud, vd, rd, *zd])

    def jac(self, t, y, h=1e-30):
        """Complex-step Jacobian (exact to round-off; finite differences are too noisy
        for the stiff k2 s term)."""
        n = y.size
        J = np.empty((n, n))
        yc = y.astype(complex)
        for j in range(n):
            yc[j] += 1j * h
            J[:, j] = np.imag(self.rhs(t, yc)) / h
            yc[j] = y[j]
        return J


def simulate_independent(m, d, k2, ref, eta0, nu0, t_eval, feedback="output", wrap=True,
                         rtol=1e-9, atol=1e-10):
    """Integrate the closed loop with Radau; return (eta (n, 3), theta (n, 3), sol)."""
    loop = ClosedLoop(m, d, k2, ref, feedback, wrap)
    y0 = loop.initial(eta0, nu0)
    t_eval = np.asarray(t_eval, dtype=float)
    sol = solve_ivp(loop.rhs, (0.0, float(t_eval[-1])), y0, method="Radau", jac=loop.jac,
                    rtol=rtol, atol=atol, dense_output=True)
    if not sol.success:
        raise RuntimeError(sol.message)
    Y = sol.sol(t_eval)
    theta = np.array([loop.f_of(t, Y[:, i])[1] for i, t in enumerate(t_eval)], dtype=float)
    return Y[:3].T, theta, sol


# =====================================================================================
# The sampled-data loop (an independent oracle for ``simulation.loop = "sampled"``)
# =====================================================================================
#
# Written from docs/realism.md, docs/scenarios.md and the module docstrings of the
# sensor, actuator, environment, plant and sampled-controller modules; it imports
# nothing from shiptrack.  The test (tests/test_independent_sampled.py) copies the plain
# numbers of a loaded scenario into the ``Sampled*`` dataclasses below.
#
# Where it deliberately differs from the library's *implementation* (same equations,
# different numerics):
#
# * filter (25): the exact solution of ``theta' = lam theta + b0 + b1 s / h`` is written
#   with the particular solution ``theta_p(s) = A + B s`` (``B = -b1 / (lam h)``,
#   ``A = (B - b0) / lam``), ``theta(h) = A + B h + e^{lam h} (theta_n - A)``, not with
#   phi functions (a Taylor series only for ``|lam h| < 1e-5``);
# * the implicit gain in the body frame, ``(J^T diag(C_f/|k2|) J + h M^-1)^-1 J^T theta``,
#   solved, not inverted; the Coriolis term of (16) as ``C(nu_a) nu_a - a_3 M S nu_a``
#   (eq 3 mapped to the body frame), not the Christoffel matrix;
# * thrusters: the applied force is three extra ODE states,
#   ``tau' = +-rate`` (ramp) / ``(target - tau)/T`` (lag) / 0, with a terminal
#   ``solve_ivp`` event where the ramp meets ``|target - tau| = rate T``; no closed form;
# * plant: Radau (rtol 1e-11), split at every sensor sample instant (so delayed samples
#   are read from integrator step ends, not from dense output), at random-force
#   switches and at the Gauss-Markov current's grid points;
# * wind loads in the algebraic form ``X = rho/2 c_x A_F a_u |a|``,
#   ``Y = rho/2 c_y A_L a_v |a|``, ``N = -c_n rho A_L L a_u a_v`` (a = apparent wind,
#   body frame), equal to the angle form of the docs;
# * first-order wave force: the incident pressure integrated over the four wetted sides
#   of the box numerically (Gauss-Legendre along each side, exact in depth), not the
#   closed form.

SAMPLE_TIME_TOL = 1e-9  # s: a sample is available at t_n when t_k + latency <= t_n + this


def _wrap_pi(a):
    """Wrap to [-pi, pi)."""
    return a - 2 * math.pi * np.floor((np.asarray(a) + math.pi) / (2 * math.pi))


def _rot(psi):
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SensorSpec:
    """One sampled sensor (GNSS: dim 2, position; compass: dim 1, heading, wrapped)."""

    rate: float
    latency: float = 0.0
    noise_std: tuple = (0.0,)
    bias: tuple = (0.0,)
    random_walk: tuple = (0.0,)
    dropout: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class SensorDraw:
    times: np.ndarray  # (n,) sample instants k / rate
    error: np.ndarray  # (n, dim) bias + random walk + white noise
    kept: np.ndarray  # (n,) False for a dropout


def draw_sensor(spec: SensorSpec, dim: int, t_final: float) -> SensorDraw:
    """The documented recipe: three PCG64 streams spawned from SeedSequence(seed), in the
    order noise, random walk, dropout; ``W(t_0) = 0``; independent (Bernoulli) dropouts."""
    n = 0
    while (n + 1) / spec.rate <= t_final * (1 + 1e-12):
        n += 1
    n += 1  # samples k = 0 .. n-1 with k / rate <= t_final
    times = np.array([k / spec.rate for k in range(n)])
    streams = [np.random.Generator(np.random.PCG64(child))
               for child in np.random.SeedSequence(spec.seed).spawn(3)]
    white = streams[0].standard_normal((n, dim))
    increments = streams[1].standard_normal((n, dim))
    u = streams[2].random(n)
    walk = np.zeros((n, dim))
    for k in range(1, n):
        walk[k] = walk[k - 1] + increments[k] / math.sqrt(spec.rate)
    noise_std = np.broadcast_to(np.asarray(spec.noise_std, dtype=float), (dim,))
    bias = np.broadcast_to(np.asarray(spec.bias, dtype=float), (dim,))
    rw = np.broadcast_to(np.asarray(spec.random_walk, dtype=float), (dim,))
    error = bias + rw * walk + noise_std * white
    kept = np.ones(n, dtype=bool) if spec.dropout == 0 else ~(u < spec.dropout)
    return SensorDraw(times, error, kept)


@dataclass(frozen=True)
class ActuatorSpec:
    limit: tuple = (math.inf,) * 3
    rate_limit: tuple = (math.inf,) * 3
    time_constant: tuple = (0.0,) * 3


@dataclass(frozen=True)
class WindSpec:
    mean_speed: float
    direction: float
    frontal_area: float
    lateral_area: float
    length: float
    cx: float
    cy: float
    cn: float
    rho_air: float
    gusts: bool = False
    height: float = 10.0
    n_components: int = 200
    f_min: float = 1.0 / 600.0
    f_max: float = 1.0
    seed: int = 0


@dataclass(frozen=True)
class WaveSpec:
    hs: float
    tp: float
    direction: float
    gamma: float | None
    n_components: int
    omega_min: float | None
    omega_max: float | None
    drift_coefficient: float
    first_order: bool
    seed: int
    length: float  # hull box
    beam: float
    draft: float
    rho: float
    g: float


@dataclass(frozen=True)
class CurrentSpec:
    """``kind`` "constant" (speed, direction) or "gauss-markov" (all fields)."""

    kind: str
    speed: float
    direction: float
    speed_std: float = 0.0
    time_constant: float = 1.0
    direction_std: float = 0.0
    direction_time_constant: float = 1.0
    dt: float = 1.0
    seed: int = 0


@dataclass(frozen=True)
class RandomForceSpec:
    magnitude: tuple
    hold: float
    seed: int


@dataclass(frozen=True)
class SampledSpec:
    """Everything the sampled loop needs, as plain numbers."""

    M_nominal: np.ndarray  # controller's model
    D_nominal: np.ndarray
    k2: float
    period: float
    ref: object  # LineRef / SinusoidRef
    M: np.ndarray  # the true ship
    D: np.ndarray
    D_abs: np.ndarray  # (3, 3, 3)
    D_sq: np.ndarray
    eta0: tuple
    nu0: tuple
    t_final: float
    gnss: SensorSpec | None = None
    compass: SensorSpec | None = None
    actuators: ActuatorSpec | None = None
    current: CurrentSpec | None = None
    wind: WindSpec | None = None
    waves: WaveSpec | None = None
    random_force: RandomForceSpec | None = None
    gain_form: str = "implicit"
    dropout_policy: str = "predict"
    singular_policy: str = "clip"
    singular_margin: float = 1e-3
    rtol: float = 1e-11
    atol: float = 1e-11


# -- environment ----------------------------------------------------------------------


def _npd(f, U0, z):
    """NPD (Froya) gust spectrum, m^2/s^2/Hz (docs/realism.md sec. 5)."""
    ft = 172.0 * f * (z / 10.0) ** (2.0 / 3.0) * (U0 / 10.0) ** -0.75
    return 320.0 * (U0 / 10.0) ** 2 * (z / 10.0) ** 0.45 / (1.0 + ft**0.468) ** (5.0 / (3 * 0.468))


def _jonswap(w, hs, tp, gamma):
    wp = 2 * math.pi / tp
    if gamma is None:  # DNV-RP-C205 rule
        r = tp / math.sqrt(hs)
        gamma = 5.0 if r <= 3.6 else (1.0 if r >= 5.0 else math.exp(5.75 - 1.15 * r))
    spm = 5.0 / 16.0 * hs**2 * wp**4 / w**5 * np.exp(-1.25 * (wp / w) ** 4)
    sig = np.where(w <= wp, 0.07, 0.09)
    return (1 - 0.287 * math.log(gamma)) * spm * gamma ** np.exp(-((w - wp) ** 2)
                                                                 / (2 * sig**2 * wp**2))


class OracleEnvironment:
    """Current (earth frame), and wind + waves + drift + random force (body frame)."""

    def __init__(self, spec: SampledSpec):
        self.spec = spec
        self.breaks = np.zeros(0)
        cur = spec.current
        self.cur_grid = None
        if cur is not None and cur.kind == "gauss-markov":
            n = math.ceil(spec.t_final / cur.dt) + 2
            ss_speed, ss_dir = np.random.SeedSequence(cur.seed).spawn(2)

            def ar1(ss, tc, std):
                phi = math.exp(-cur.dt / tc)
                w = np.random.Generator(np.random.PCG64(ss)).standard_normal(n)
                x = [std * w[0]]
                for k in range(1, n):
                    x.append(phi * x[-1] + std * math.sqrt(1 - phi * phi) * w[k])
                return np.array(x)

            times = np.arange(n) * cur.dt
            speed = np.maximum(cur.speed + ar1(ss_speed, cur.time_constant, cur.speed_std), 0.0)
            direction = cur.direction + ar1(ss_dir, cur.direction_time_constant,
                                            cur.direction_std)
            self.cur_grid = (times, speed, direction)
            self.breaks = np.concatenate((self.breaks, times))
        self.gust = None
        w = spec.wind
        if w is not None and w.gusts and w.mean_speed > 0:
            rng = np.random.Generator(np.random.PCG64(w.seed))
            edges = np.geomspace(w.f_min, w.f_max, w.n_components + 1)
            df = edges[1:] - edges[:-1]
            f = edges[:-1] + rng.random(w.n_components) * df
            amp = np.sqrt(2 * _npd(f, w.mean_speed, w.height) * df)
            phase = rng.uniform(0.0, 2 * math.pi, w.n_components)
            self.gust = (f, amp, phase)
        self.sea = None
        wv = spec.waves
        if wv is not None:
            wp = 2 * math.pi / wv.tp
            lo = 0.5 * wp if wv.omega_min is None else wv.omega_min
            hi = 4.0 * wp if wv.omega_max is None else wv.omega_max
            rng = np.random.Generator(np.random.PCG64(wv.seed))
            edges = np.linspace(lo, hi, wv.n_components + 1)
            dw = edges[1:] - edges[:-1]
            om = edges[:-1] + rng.random(wv.n_components) * dw
            amp = np.sqrt(2 * _jonswap(om, wv.hs, wv.tp, wv.gamma) * dw)
            ph = rng.uniform(0.0, 2 * math.pi, wv.n_components)
            k = om * om / wv.g
            self.sea = (om, k, amp, ph)
            self.pre = wv.rho * wv.g * amp * (1 - np.exp(-k * wv.draft)) / k
            # Gauss-Legendre nodes on the four sides (bow, stern, starboard, port); enough
            # nodes for the shortest wave (n >~ q/2 + 20 for cos(q s) on [-1, 1])
            L, B = wv.length, wv.beam
            n = int(math.ceil(0.6 * k.max() * max(L, B) / 2)) + 24
            s_, w_ = np.polynomial.legendre.leggauss(n)
            one = np.ones(n)
            self.quad = tuple(np.concatenate(c) for c in zip(
                (L / 2 * one, s_ * B / 2, one, 0 * one, w_ * B / 2),
                (-L / 2 * one, s_ * B / 2, -one, 0 * one, w_ * B / 2),
                (s_ * L / 2, B / 2 * one, 0 * one, one, w_ * L / 2),
                (s_ * L / 2, -B / 2 * one, 0 * one, -one, w_ * L / 2),
            ))
        self.rand = None
        rf = spec.random_force
        if rf is not None:
            n = max(1, math.ceil(spec.t_final / rf.hold - 1e-9))
            rng = np.random.Generator(np.random.PCG64(rf.seed))
            values = rng.uniform(-1.0, 1.0, size=(n, 3)) * np.asarray(rf.magnitude, dtype=float)
            self.rand = (rf.hold, values)
            self.breaks = np.concatenate((self.breaks, np.arange(1, n) * rf.hold))

    def current(self, t):
        cur = self.spec.current
        if cur is None:
            return 0.0, 0.0
        if self.cur_grid is None:
            return cur.speed * math.cos(cur.direction), cur.speed * math.sin(cur.direction)
        times, speed, direction = self.cur_grid
        k = min(max(int(math.floor(t / cur.dt)), 0), times.size - 2)
        a = (t - times[k]) / cur.dt
        sp = speed[k] + a * (speed[k + 1] - speed[k])
        d = direction[k] + a * (direction[k + 1] - direction[k])
        return sp * math.cos(d), sp * math.sin(d)

    def wind_force(self, t, psi, u, v):
        w = self.spec.wind
        if w is None or w.mean_speed == 0:
            return np.zeros(3)
        U = w.mean_speed
        if self.gust is not None:
            f, amp, phase = self.gust
            U = U + float(np.sum(amp * np.cos(2 * math.pi * f * t + phase)))
        wx, wy = U * math.cos(w.direction), U * math.sin(w.direction)
        c, s = math.cos(psi), math.sin(psi)
        au = c * wx + s * wy - u  # apparent wind, body frame
        av = -s * wx + c * wy - v
        speed = math.hypot(au, av)
        half = 0.5 * w.rho_air
        return np.array([half * w.cx * w.frontal_area * au * speed,
                         half * w.cy * w.lateral_area * av * speed,
                         -w.cn * w.rho_air * w.lateral_area * w.length * au * av])

    def wave_force(self, t, x, y, psi):
        wv = self.spec.waves
        if wv is None:
            return np.zeros(3)
        om, k, amp, ph = self.sea
        chi = wv.direction - psi
        out = np.zeros(3)
        if wv.drift_coefficient > 0:
            width = wv.length * abs(math.sin(chi)) + wv.beam * abs(math.cos(chi))
            F = (wv.drift_coefficient * 0.5 * wv.rho * wv.g * width
                 * float(np.sum(amp**2 * (1 - np.exp(-2 * k * wv.draft)))))
            out += [F * math.cos(chi), F * math.sin(chi), 0.0]
        if wv.first_order:
            # incident pressure p = rho g a e^{k z} cos(w t + p - k.x), z up, integrated
            # over the wetted sides (force -p n dS, n outward); depth integral exact.
            kx, ky = k * math.cos(chi), k * math.sin(chi)  # body-frame wave vector
            base = om * t + ph - k * (x * math.cos(wv.direction) + y * math.sin(wv.direction))
            xi, eta, nx, ny, wq = self.quad
            p = self.pre[:, None] * np.cos(base[:, None] - kx[:, None] * xi - ky[:, None] * eta)
            p = p @ np.stack((wq * nx, wq * ny, wq * (xi * ny - eta * nx)), axis=1)
            out -= p.sum(axis=0)
        return out

    def random_force(self, t_piece):
        """The held random force on the integration piece that starts at ``t_piece``
        (pieces are split at the switches, so the value is fixed per piece)."""
        if self.rand is None:
            return np.zeros(3)
        hold, values = self.rand
        i = min(max(int(math.floor(t_piece / hold + 1e-9)), 0), len(values) - 1)
        return values[i]

    def force(self, t, eta, nu, t_piece):
        return (self.wind_force(t, eta[2], nu[0], nu[1])
                + self.wave_force(t, eta[0], eta[1], eta[2]) + self.random_force(t_piece))


# -- the controller -------------------------------------------------------------------


def filter_theta_step(theta, e_prev, e_new, h, k2):
    """Exact solution over ``h`` of ``theta' = lam theta + b0 + b1 s / h`` per axis
    (filter (25) with ``e`` linear between samples and ``C_f`` frozen at ``theta``)."""
    out = np.empty(3)
    for i in range(3):
        a0 = math.atan(float(_wrap_pi(e_prev[i])) if i == 2 else e_prev[i])
        a1 = math.atan(float(_wrap_pi(e_new[i])) if i == 2 else e_new[i])
        c = math.cos(theta[i]) ** 2
        lam = k2 - c
        b0 = (c + k2) * a0 + k2 * (e_new[i] - e_prev[i]) / h
        b1 = (c + k2) * (a1 - a0)
        z = lam * h
        if abs(z) < 1e-5:  # Taylor: theta(h) = theta + h (lam theta + b0 + b1/2) + ...
            d1 = lam * theta[i] + b0
            out[i] = theta[i] + h * (d1 + b1 / 2) + h * h * (lam * d1 + b1 / h) / 2
            continue
        B = -b1 / (lam * h)
        A = (B - b0) / lam
        out[i] = A + B * h + math.exp(z) * (theta[i] - A)
    return out


def body_command(M, D, psi, e_wr, theta, k2, v_d, a_d, h, gain_form="implicit"):
    """Law (16), corrected, in the body frame from the pose used (``psi``), the wrapped
    error ``e_wr`` and ``theta``; implicit (backward-Euler) or literal high-gain term."""
    M = np.asarray(M, dtype=float)
    D = np.asarray(D, dtype=float)
    J = _rot(psi)
    Ae = np.arctan(e_wr)
    Ce = 1.0 / (1.0 + e_wr * e_wr)
    Cf = np.cos(theta) ** 2
    alpha = np.asarray(v_d) - theta - Ae
    nu_a = J.T @ alpha
    b = Ce * (-theta - Ae) + Cf * (-theta + Ae) - np.asarray(a_d)
    p = M @ nu_a  # C(nu_a) nu_a - a3 M S nu_a  (body image of C_eta(alpha) alpha)
    cor = np.array([-p[1] * nu_a[2], p[0] * nu_a[2], p[1] * nu_a[0] - p[0] * nu_a[1]])
    cor -= alpha[2] * (M @ np.array([-nu_a[1], nu_a[0], 0.0]))
    if gain_form == "explicit" or not k2 < 0:
        high = J.T @ (-k2 * theta / Cf)
    else:
        A = J.T @ np.diag(Cf / abs(k2)) @ J + h * np.linalg.inv(M)
        high = np.linalg.solve(A, J.T @ theta)
    return high - J.T @ Ae - M @ (J.T @ b) + cor + D @ nu_a


class OracleController:
    """The sampled controller, with mutable state."""

    def __init__(self, spec: SampledSpec):
        self.spec = spec
        self.waiting = True
        self.stopped = False
        self.t = None
        self.eta = None
        self.e = None
        self.theta = np.zeros(3)
        self.n_clipped = 0
        self.n_pos_missing = 0
        self.n_hdg_missing = 0

    def step(self, t, pos, hdg):
        sp = self.spec
        self.n_pos_missing += pos is None
        self.n_hdg_missing += hdg is None
        if self.stopped:
            return np.zeros(3)
        if self.waiting:
            if pos is None or hdg is None:
                return np.zeros(3)
            eta = np.array([pos[0], pos[1], hdg], dtype=float)
        else:
            if sp.dropout_policy == "predict":
                v_prev = sp.ref(self.t)[1]
                e_wr = self.e.copy()
                e_wr[2] = _wrap_pi(e_wr[2])
                guess = self.eta + (t - self.t) * (v_prev - self.theta - np.arctan(e_wr))
            else:
                guess = self.eta.copy()
            eta = guess.copy()
            if pos is not None:
                eta[:2] = pos
            if hdg is not None:
                eta[2] = guess[2] + _wrap_pi(hdg - guess[2])
        eta_d, v_d, a_d = sp.ref(t)
        e = eta - eta_d
        if self.waiting:
            theta = np.zeros(3)
        else:
            theta = filter_theta_step(self.theta, self.e, e, t - self.t, sp.k2)
        lim = math.pi / 2 - sp.singular_margin
        if np.any(np.abs(theta) > lim):
            self.n_clipped += 1
            theta = np.minimum(np.maximum(theta, -lim), lim)
            if sp.singular_policy == "stop":
                self.stopped = True
        self.waiting = False
        self.t, self.eta, self.e, self.theta = t, eta, e, theta
        if self.stopped:
            return np.zeros(3)
        e_wr = e.copy()
        e_wr[2] = _wrap_pi(e_wr[2])
        return body_command(sp.M_nominal, sp.D_nominal, eta[2], e_wr, theta, sp.k2, v_d,
                            a_d, sp.period, sp.gain_form)


# -- the loop -------------------------------------------------------------------------


@dataclass
class SampledRun:
    t: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    theta: np.ndarray
    eta_used: np.ndarray
    position_measured: np.ndarray
    heading_measured: np.ndarray
    tau_command: np.ndarray
    tau_applied: np.ndarray
    tau_env: np.ndarray
    current: np.ndarray
    stats: dict


def _plant_rhs(spec, env, t, y, tau, t_piece):
    x, yy, psi, u, v, r = y[:6]
    c, s = math.cos(psi), math.sin(psi)
    vx, vy = env.current(t)
    nu = np.array([u, v, r])
    nu_r = np.array([u - (c * vx + s * vy), v - (-s * vx + c * vy), r])
    Dm = spec.D + sum(abs(nu_r[j]) * spec.D_abs[j] + nu_r[j] ** 2 * spec.D_sq[j]
                      for j in range(3))
    p = spec.M @ nu
    cor = np.array([-p[1] * r, p[0] * r, p[1] * u - p[0] * v])
    total = tau + env.force(t, y[:3], nu, t_piece)
    nu_dot = np.linalg.solve(spec.M, total - cor - Dm @ nu_r)
    return np.array([c * u - s * v, s * u + c * v, r, *nu_dot])


def _piece(spec, env, mode, direction, target, R, T, t_piece):
    """Right-hand side ``[eta, nu, tau_applied]'`` on one piece, and the ramp-end events.

    Thruster axis modes: 0 hold (``tau' = 0``), 1 ramp (``tau' = direction * rate``),
    2 lag (``tau' = (target - tau) / T``)."""

    def rhs(tt, z):
        tau_dot = np.zeros(3)
        for i in range(3):
            if mode[i] == 1:
                tau_dot[i] = direction[i] * R[i]
            elif mode[i] == 2:
                tau_dot[i] = (target[i] - z[6 + i]) / T[i]
        return np.concatenate((_plant_rhs(spec, env, tt, z[:6], z[6:], t_piece), tau_dot))

    events = []
    for i in range(3):
        if mode[i] == 1:
            def ev(tt, z, i=i):  # |target - tau| - rate T, falling through zero
                return direction[i] * (target[i] - z[6 + i]) - R[i] * T[i]

            ev.terminal = True
            ev.direction = -1
            ev.axis = i
            events.append(ev)
    return rhs, events


def simulate_sampled_oracle(spec: SampledSpec) -> SampledRun:
    """The sampled-data loop: ticks ``t_n = n h``, sensors, controller, thrusters, plant."""
    h = spec.period
    n_last = 0
    while (n_last + 1) * h <= spec.t_final * (1 + 1e-12):
        n_last += 1
    env = OracleEnvironment(spec)
    ctrl = OracleController(spec)
    sensors = {}
    for name, dim in (("gnss", 2), ("compass", 1)):
        sensor = getattr(spec, name)
        if sensor is not None:
            sensors[name] = (sensor, draw_sensor(sensor, dim, spec.t_final), {}, [-1])
    act = spec.actuators
    lim = R = T = instant = None
    if act is not None:
        lim = np.asarray(act.limit, dtype=float)
        R = np.asarray(act.rate_limit, dtype=float)
        T = np.asarray(act.time_constant, dtype=float)
        instant = np.isinf(R) & (T == 0)
    tau_a = np.zeros(3)
    y = np.array([*spec.eta0, *spec.nu0], dtype=float)
    atol = np.full(6, spec.atol)

    def store(t, state):  # true state at a sensor sample instant
        for sensor, _draw, truth, _last in sensors.values():
            k = round(t * sensor.rate)
            if abs(k / sensor.rate - t) < 1e-9:
                truth[k] = state.copy()

    store(0.0, y)
    rec = {k: [] for k in ("t", "eta", "nu", "theta", "used", "pos", "hdg", "cmd", "app", "env",
                           "cur")}
    nfev = 0
    time_sat, time_ramp = np.zeros(3), np.zeros(3)
    for n in range(n_last + 1):
        t = n * h
        meas = {}
        for name, (sensor, draw, truth, last) in sensors.items():
            k = last[0] + 1
            newest = None
            while k < draw.times.size and draw.times[k] + sensor.latency <= t + SAMPLE_TIME_TOL:
                if draw.kept[k]:
                    newest = k
                k += 1
            if newest is None:
                continue
            last[0] = newest
            truth_k = truth[newest]
            if name == "gnss":
                meas[name] = truth_k[:2] + draw.error[newest]
            else:
                meas[name] = float(_wrap_pi(truth_k[2] + draw.error[newest][0]))
        if spec.gnss is None:
            meas["gnss"] = y[:2].copy()  # ideal sensor
        if spec.compass is None:
            meas["compass"] = float(_wrap_pi(y[2]))
        cmd = ctrl.step(t, meas.get("gnss"), meas.get("compass"))
        if act is None:
            target = cmd.copy()
            tau_a = cmd.copy()
        else:
            target = np.minimum(np.maximum(cmd, -lim), lim)
            tau_a = np.where(instant, target, tau_a)
        rec["t"].append(t)
        rec["eta"].append(y[:3].copy())
        rec["nu"].append(y[3:].copy())
        rec["theta"].append(ctrl.theta.copy())
        rec["used"].append(np.full(3, np.nan) if ctrl.eta is None else ctrl.eta.copy())
        rec["pos"].append(meas.get("gnss", np.full(2, np.nan)) if spec.gnss is not None
                          else np.full(2, np.nan))
        rec["hdg"].append(meas.get("compass", np.nan) if spec.compass is not None else np.nan)
        rec["cmd"].append(cmd)
        rec["app"].append(tau_a.copy())
        rec["env"].append(env.force(t, y[:3], y[3:], t))
        rec["cur"].append(np.array(env.current(t)))
        if n == n_last or ctrl.stopped:
            break
        t1 = (n + 1) * h
        cuts = [t, t1]
        for _sensor, draw, _truth, _last in sensors.values():
            cuts += [tk for tk in draw.times if t < tk < t1]
        cuts += [b for b in env.breaks if t < b < t1]
        cuts = sorted(cuts)
        edges = [cuts[0]]
        for c_ in cuts[1:]:
            if c_ - edges[-1] > 1e-9:
                edges.append(c_)
        edges[-1] = t1
        # thruster modes per axis: 0 hold, 1 ramp, 2 lag
        if act is None:
            mode = np.zeros(3, dtype=int)
            direction = np.zeros(3)
        else:
            gap = target - tau_a
            ramp = np.isfinite(R) & (np.abs(gap) > np.where(np.isfinite(R), R * T, 0.0))
            mode = np.where(ramp, 1, np.where((T > 0) & ~instant, 2, 0))
            direction = np.sign(gap)
            time_sat += h * (np.abs(cmd) > lim)
        for a, b in zip(edges[:-1], edges[1:]):
            t0 = a
            while t0 < b - 1e-13:
                z0 = np.concatenate((y, tau_a))

                rhs, events = _piece(spec, env, mode, direction, target, R, T, a)
                scale = np.concatenate((atol, spec.atol * (1.0 + np.abs(np.where(
                    np.isfinite(target), target, 0.0)))))
                sol = solve_ivp(rhs, (t0, b), z0, method="Radau", rtol=spec.rtol, atol=scale,
                                events=events or None)
                nfev += sol.nfev
                time_ramp += (mode == 1) * (sol.t[-1] - t0)
                if sol.status < 0:
                    raise RuntimeError(sol.message)
                z = sol.y[:, -1]
                y, tau_a = z[:6].copy(), z[6:].copy()
                if sol.status == 1:  # a ramp ended: switch that axis to the lag (or hold)
                    t_ev = float(sol.t[-1])
                    mode = mode.copy()
                    for ev, te in zip(events, sol.t_events):
                        if te.size:
                            i = ev.axis
                            if T[i] > 0:
                                mode[i] = 2
                            else:
                                mode[i] = 0
                                tau_a[i] = target[i]
                    t0 = t_ev
                else:
                    t0 = b
            store(b, y)
    arr = {k: np.array(v, dtype=float) for k, v in rec.items()}
    stats = {"n_clipped": ctrl.n_clipped, "n_position_missing": ctrl.n_pos_missing,
             "n_heading_missing": ctrl.n_hdg_missing, "nfev": nfev,
             "time_saturated": time_sat, "time_rate_limited": time_ramp}
    return SampledRun(arr["t"], arr["eta"], arr["nu"], arr["theta"], arr["used"], arr["pos"],
                      arr["hdg"], arr["cmd"], arr["app"], arr["env"], arr["cur"], stats)
