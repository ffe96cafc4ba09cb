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
