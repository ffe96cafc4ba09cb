"""Compiled closed-loop kernels: right-hand side, analytic Jacobian, controller step.

Every kernel is a ``numba.njit(cache=True)`` function of plain float64 arrays, so
the integrator in :mod:`shiptrack.fast.integrator` calls them without touching
the Python interpreter.  They compute exactly the mathematics of
:mod:`shiptrack.simulate` in its ``"theta"`` filter form (``y = [eta, nu,
theta]``, ``theta = Atan f``): the plant (1), the corrected control law (16)
and the filter (12) written for ``theta``.  For output feedback, filter (25)
in the variable ``theta = xi + k2 e`` of eq (24) is the same ODE, so both
feedback modes share these kernels.

The control law is evaluated in the body frame.  With ``beta = J^T alpha``,
``G = J^T (k2 theta / C_f + Atan e)`` and ``B = J^T bracket`` (the
``M_eta(...)`` bracket of (16)), the identities ``J^T M_eta = M J^T``,
``J^T D_eta = D J^T`` and ``J^T C_eta(alpha) alpha = C(beta) beta - beta_3 M S
beta`` (eq 3 with ``J' = J S r``; equal to the Christoffel form's
``C_chr(alpha) alpha``, see the notes on eq 3) give

``tau = -G - M (B + beta_3 S beta) + C(beta) beta + D beta``

(controller's ``M``, ``D``), which needs no 3x3 matrix products at run time;
then ``nu' = M^{-1} (tau + tau_w - C(nu) nu - D nu)`` with the plant's.

Parameter vector
----------------
``p`` (length :data:`N_PARAMS`) packs the plant's ``M``, ``M^{-1}``, ``D``
(row-major 3x3 each), ``k2``, the reference, and the controller's model ``M``
and ``D`` (which may differ from the plant's).  Both built-in references are closed form:
``eta_d(t) = c0 + c1 t + a sin(omega t + phase)`` covers
:class:`~shiptrack.reference.Sinusoid` (``c1 = 0``) and
:class:`~shiptrack.reference.Line` (``a = 0``) with one code path.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "N_STATE",
    "N_PARAMS",
    "P_M",
    "P_MINV",
    "P_D",
    "P_K2",
    "P_C0",
    "P_C1",
    "P_AMP",
    "P_OMEGA",
    "P_PHASE",
    "P_MC",
    "P_DC",
    "reference_eval",
    "rhs",
    "jacobian",
    "controller_step",
    "signals",
]

#: Closed-loop state size: ``[x, y, psi, u, v, r, theta_x, theta_y, theta_psi]``.
N_STATE = 9
P_M = 0
P_MINV = 9
P_D = 18
P_K2 = 27
P_C0 = 28
P_C1 = 31
P_AMP = 34
P_OMEGA = 37
P_PHASE = 40
P_MC = 43
P_DC = 52
#: Length of the parameter vector ``p``.
N_PARAMS = 61

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _wrap(a: float) -> float:
    """Wrap to ``[-pi, pi)`` exactly as :func:`shiptrack.model.wrap_angle` does."""
    return a - _TWO_PI * math.floor((a + math.pi) / _TWO_PI)


@njit(cache=True, inline="always")
def _mv(p, off, x0, x1, x2):
    """``A @ x`` for the row-major 3x3 matrix ``A = p[off:off+9]``."""
    return (
        p[off] * x0 + p[off + 1] * x1 + p[off + 2] * x2,
        p[off + 3] * x0 + p[off + 4] * x1 + p[off + 5] * x2,
        p[off + 6] * x0 + p[off + 7] * x1 + p[off + 8] * x2,
    )


@njit(cache=True, inline="always")
def _coriolis_times(p, off, w0, w1, w2):
    """``C(w) w`` of eq (1), physical sign, ``M = p[off:off+9]``, ``q = M[:2] w``.

    ``C(w) w = [-q1 w2, q0 w2, q1 w0 - q0 w1]``.
    """
    q0 = p[off] * w0 + p[off + 1] * w1 + p[off + 2] * w2
    q1 = p[off + 3] * w0 + p[off + 4] * w1 + p[off + 5] * w2
    return -q1 * w2, q0 * w2, q1 * w0 - q0 * w1


@njit(cache=True)
def reference_eval(t: float, p: np.ndarray, out: np.ndarray) -> None:
    """Reference ``eta_d``, ``eta_d'``, ``eta_d''`` at time ``t`` into ``out`` (3, 3).

    ``eta_d = c0 + c1 t + a sin(omega t + phase)`` per axis (see the module
    docstring); rows of ``out`` are the value, rate and acceleration.
    """
    for i in range(3):
        a = p[P_AMP + i]
        w = p[P_OMEGA + i]
        arg = w * t + p[P_PHASE + i]
        s = math.sin(arg)
        out[0, i] = p[P_C0 + i] + p[P_C1 + i] * t + a * s
        out[1, i] = p[P_C1 + i] + a * w * math.cos(arg)
        out[2, i] = -a * w * w * s


@njit(cache=True, inline="always")
def _ref_axis(t, p, i):
    a = p[P_AMP + i]
    w = p[P_OMEGA + i]
    arg = w * t + p[P_PHASE + i]
    s = math.sin(arg)
    return (
        p[P_C0 + i] + p[P_C1 + i] * t + a * s,
        p[P_C1 + i] + a * w * math.cos(arg),
        -a * w * w * s,
    )


@njit(cache=True, inline="always")
def _axis_terms(k2, e, th, vd, ad):
    """Per-axis scalars of (10)-(16): ``Atan e``, ``C_e``, ``C_f``, ``g``, ``alpha``, bracket."""
    Ae = math.atan(e)
    Ce = 1.0 / (1.0 + e * e)
    c = math.cos(th)
    Cf = c * c
    g = k2 * th / Cf + Ae
    alpha = -th - Ae + vd
    br = Ce * (-th - Ae) + Cf * (-th + Ae) - ad
    return Ae, Ce, Cf, g, alpha, br


@njit(cache=True, inline="always")
def _body_command(p, c, s, g0, g1, g2, a0, a1, a2, b0, b1, b2):
    """Control law (16) in the body frame from the earth-frame ``g``, ``alpha``, bracket.

    ``tau = -G - M (B + beta_3 S beta) + C(beta) beta + D beta`` with the
    controller's ``M`` and ``D``, ``G = J^T g``, ``beta = J^T alpha``,
    ``B = J^T bracket``.  Returns ``(tau, beta)``.
    """
    G0, G1 = c * g0 + s * g1, -s * g0 + c * g1
    be0, be1, be2 = c * a0 + s * a1, -s * a0 + c * a1, a2
    B0, B1 = c * b0 + s * b1, -s * b0 + c * b1
    cb0, cb1, cb2 = _coriolis_times(p, P_MC, be0, be1, be2)
    db0, db1, db2 = _mv(p, P_DC, be0, be1, be2)
    mb0, mb1, mb2 = _mv(p, P_MC, B0 - be2 * be1, B1 + be2 * be0, b2)
    return (
        -G0 - mb0 + cb0 + db0,
        -G1 - mb1 + cb1 + db1,
        -g2 - mb2 + cb2 + db2,
        be0,
        be1,
        be2,
    )


@njit(cache=True)
def rhs(t: float, y: np.ndarray, p: np.ndarray, tau_w: np.ndarray, dy: np.ndarray) -> None:
    """Closed-loop derivative ``y' = F(t, y)`` into ``dy``: eqs (1), (16), (12).

    Parameters
    ----------
    t : float
        Time, s.
    y : ndarray (9,)
        ``[eta, nu, theta]``.
    p : ndarray (N_PARAMS,)
        Packed parameters (module docstring).
    tau_w : ndarray (3,)
        Body-frame disturbance of the current segment, N, N, N m.
    dy : ndarray (9,)
        Output.
    """
    k2 = p[P_K2]
    psi = y[2]
    u, v, r = y[3], y[4], y[5]
    d0, vd0, ad0 = _ref_axis(t, p, 0)
    d1, vd1, ad1 = _ref_axis(t, p, 1)
    d2, vd2, ad2 = _ref_axis(t, p, 2)
    e0 = y[0] - d0
    e1 = y[1] - d1
    e2 = _wrap(psi - d2)
    th0, th1, th2 = y[6], y[7], y[8]
    A0, _, C0, g0, a0, b0 = _axis_terms(k2, e0, th0, vd0, ad0)
    A1, _, C1, g1, a1, b1 = _axis_terms(k2, e1, th1, vd1, ad1)
    A2, _, C2, g2, a2, b2 = _axis_terms(k2, e2, th2, vd2, ad2)
    c = math.cos(psi)
    s = math.sin(psi)
    # eq (1), kinematics: eta' = J(psi) nu
    xd = c * u - s * v
    yd = s * u + c * v
    t0, t1, t2, _, _, _ = _body_command(p, c, s, g0, g1, g2, a0, a1, a2, b0, b1, b2)
    # eq (1): nu' = M^{-1} (tau + tau_w - C(nu) nu - D nu), plant's M and D
    cn0, cn1, cn2 = _coriolis_times(p, P_M, u, v, r)
    dn0, dn1, dn2 = _mv(p, P_D, u, v, r)
    m0, m1, m2 = _mv(
        p, P_MINV,
        t0 + tau_w[0] - cn0 - dn0, t1 + tau_w[1] - cn1 - dn1, t2 + tau_w[2] - cn2 - dn2,
    )
    dy[0] = xd
    dy[1] = yd
    dy[2] = r
    dy[3] = m0
    dy[4] = m1
    dy[5] = m2
    # filter (12) for theta: theta' = C_f (Atan e - theta) + k2 s
    dy[6] = C0 * (A0 - th0) + k2 * (A0 + th0 + xd - vd0)
    dy[7] = C1 * (A1 - th1) + k2 * (A1 + th1 + yd - vd1)
    dy[8] = C2 * (A2 - th2) + k2 * (A2 + th2 + r - vd2)


@njit(cache=True, inline="always")
def _axis_partials(k2, e, th, Ae, Ce, Cf):
    """Partials of ``g``, ``alpha``, bracket and ``theta'`` in ``e_i`` and ``theta_i``."""
    dCe = -2.0 * e * Ce * Ce
    s2 = math.sin(2.0 * th)
    g_e = Ce
    g_t = k2 * (1.0 + 2.0 * th * math.tan(th)) / Cf
    br_e = dCe * (-th - Ae) - Ce * Ce + Cf * Ce
    br_t = -Ce - s2 * (Ae - th) - Cf
    f_e = (Cf + k2) * Ce
    f_t = -s2 * (Ae - th) - Cf + k2
    return g_e, g_t, br_e, br_t, f_e, f_t


@njit(cache=True)
def _coriolis_partial(p, off, w0, w1, w2, out):
    """``out = d(C(w) w)/dw`` (3, 3) for ``M = p[off:off+9]``, ``q = M[:2] w``."""
    M0, M1, M2 = p[off], p[off + 1], p[off + 2]
    M3, M4, M5 = p[off + 3], p[off + 4], p[off + 5]
    q0 = M0 * w0 + M1 * w1 + M2 * w2
    q1 = M3 * w0 + M4 * w1 + M5 * w2
    out[0, 0] = -w2 * M3
    out[0, 1] = -w2 * M4
    out[0, 2] = -w2 * M5 - q1
    out[1, 0] = w2 * M0
    out[1, 1] = w2 * M1
    out[1, 2] = w2 * M2 + q0
    out[2, 0] = w0 * M3 + q1 - w1 * M0
    out[2, 1] = w0 * M4 - w1 * M1 - q0
    out[2, 2] = w0 * M5 - w1 * M2


@njit(cache=True)
def jacobian(t: float, y: np.ndarray, p: np.ndarray, jac: np.ndarray, work: np.ndarray) -> None:
    """Analytic Jacobian ``dF/dy`` (9, 9) of :func:`rhs` into ``jac``.

    The disturbance is additive in (1), so the Jacobian does not depend on it.
    ``work`` is scratch space of shape (20, 6).  Derivation: chain rule through
    the body-frame form of the module docstring, with
    ``d(J^T w)/dpsi = -S J^T w``; the heading wrap is locally the identity.
    """
    k2 = p[P_K2]
    psi = y[2]
    u, v, r = y[3], y[4], y[5]
    c = math.cos(psi)
    s = math.sin(psi)
    dG = work[0:3]
    dbe = work[3:6]
    dB = work[6:9]
    Q = work[9:12, 0:3]
    K = work[12:15, 0:3]
    ee = work[15, 0:3]
    gv = work[15, 3:6]
    av = work[16, 0:3]
    bv = work[16, 3:6]
    dtau = work[17:20]
    for i in range(3):
        di, vdi, adi = _ref_axis(t, p, i)
        ee[i] = y[i] - di
    ee[2] = _wrap(ee[2])
    work[0:9, :] = 0.0
    JT = ((c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0))
    jac[:, :] = 0.0
    for i in range(3):
        di, vdi, adi = _ref_axis(t, p, i)
        th = y[6 + i]
        Ae, Ce, Cf, g, al, br = _axis_terms(k2, ee[i], th, vdi, adi)
        gv[i], av[i], bv[i] = g, al, br
        g_e, g_t, br_e, br_t, f_e, f_t = _axis_partials(k2, ee[i], th, Ae, Ce, Cf)
        for k in range(3):
            Jki = JT[k][i]
            dG[k, i] = Jki * g_e
            dG[k, 3 + i] = Jki * g_t
            dbe[k, i] = -Jki * Ce
            dbe[k, 3 + i] = -Jki
            dB[k, i] = Jki * br_e
            dB[k, 3 + i] = Jki * br_t
        # filter rows
        jac[6 + i, i] = f_e
        jac[6 + i, 6 + i] = f_t
    # rotation of the body-frame vectors: d(J^T w)/dpsi += [W1, -W0, 0]
    G0, G1 = c * gv[0] + s * gv[1], -s * gv[0] + c * gv[1]
    be0, be1, be2 = c * av[0] + s * av[1], -s * av[0] + c * av[1], av[2]
    B0, B1 = c * bv[0] + s * bv[1], -s * bv[0] + c * bv[1]
    dG[0, 2] += G1
    dG[1, 2] -= G0
    dbe[0, 2] += be1
    dbe[1, 2] -= be0
    dB[0, 2] += B1
    dB[1, 2] -= B0
    # K = d tau / d beta = Q_c(beta) + D_c - M_c (beta_3 S + (S beta) e_3^T)
    _coriolis_partial(p, P_MC, be0, be1, be2, K)
    for a in range(3):
        mc0 = p[P_MC + 3 * a]
        mc1 = p[P_MC + 3 * a + 1]
        for b in range(3):
            K[a, b] += p[P_DC + 3 * a + b]
        K[a, 0] -= mc1 * be2
        K[a, 1] += mc0 * be2
        K[a, 2] -= -mc0 * be1 + mc1 * be0
    # d tau / d(eta, theta) = -dG - M_c dB + K dbeta
    for a in range(3):
        for col in range(6):
            acc = -dG[a, col]
            for m in range(3):
                acc += -p[P_MC + 3 * a + m] * dB[m, col] + K[a, m] * dbe[m, col]
            dtau[a, col] = acc
    # d nu' / d(eta, theta) = M^{-1} d tau  (plant's M)
    for a in range(3):
        for col in range(6):
            acc = 0.0
            for m in range(3):
                acc += p[P_MINV + 3 * a + m] * dtau[m, col]
            jac[3 + a, col if col < 3 else col + 3] = acc
    # d nu' / d nu = -M^{-1} (Q(nu) + D)  (plant's M and D)
    _coriolis_partial(p, P_M, u, v, r, Q)
    for a in range(3):
        for b in range(3):
            Q[a, b] += p[P_D + 3 * a + b]
    for a in range(3):
        for b in range(3):
            acc = 0.0
            for m in range(3):
                acc -= p[P_MINV + 3 * a + m] * Q[m, b]
            jac[3 + a, 3 + b] = acc
    # kinematics eta' = J nu
    xd = c * u - s * v
    yd = s * u + c * v
    jac[0, 2] = -yd
    jac[1, 2] = xd
    jac[0, 3] = c
    jac[0, 4] = -s
    jac[1, 3] = s
    jac[1, 4] = c
    jac[2, 5] = 1.0
    # filter: k2 d(eta')/d(psi, nu)
    jac[6, 2] += -k2 * yd
    jac[7, 2] += k2 * xd
    jac[6, 3] = k2 * c
    jac[6, 4] = -k2 * s
    jac[7, 3] = k2 * s
    jac[7, 4] = k2 * c
    jac[8, 5] = k2


@njit(cache=True)
def controller_step(
    t: float, eta: np.ndarray, theta: np.ndarray, p: np.ndarray, tau: np.ndarray
) -> None:
    """Body-frame command ``tau`` of control law (16), corrected, into ``tau``.

    Uses only the measured pose ``eta``, the filter variable ``theta = Atan f``
    and the reference at ``t``: no velocity (the output-feedback property).
    """
    k2 = p[P_K2]
    psi = eta[2]
    d0, vd0, ad0 = _ref_axis(t, p, 0)
    d1, vd1, ad1 = _ref_axis(t, p, 1)
    d2, vd2, ad2 = _ref_axis(t, p, 2)
    _, _, _, g0, a0, b0 = _axis_terms(k2, eta[0] - d0, theta[0], vd0, ad0)
    _, _, _, g1, a1, b1 = _axis_terms(k2, eta[1] - d1, theta[1], vd1, ad1)
    _, _, _, g2, a2, b2 = _axis_terms(k2, _wrap(psi - d2), theta[2], vd2, ad2)
    c = math.cos(psi)
    s = math.sin(psi)
    t0, t1, t2, _, _, _ = _body_command(p, c, s, g0, g1, g2, a0, a1, a2, b0, b1, b2)
    tau[0] = t0
    tau[1] = t1
    tau[2] = t2


@njit(cache=True)
def signals(t: np.ndarray, Y: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Derived signals on the output samples, into ``out`` (n, 16).

    Columns: ``eta_d`` (3), wrapped ``e`` (3), ``tau`` (3), ``theta`` (3),
    ``xi = theta - k2 e_lift`` (3, eq 24) and the Lyapunov function ``V`` of
    eq (13), evaluated as :func:`shiptrack.control_law.lyapunov` does.
    """
    k2 = p[P_K2]
    ref = np.empty((3, 3))
    tau = np.empty(3)
    sv = np.empty(3)
    for n in range(t.shape[0]):
        reference_eval(t[n], p, ref)
        eta = Y[n, 0:3]
        theta = Y[n, 6:9]
        psi = eta[2]
        c = math.cos(psi)
        s = math.sin(psi)
        controller_step(t[n], eta, theta, p, tau)
        xd = c * Y[n, 3] - s * Y[n, 4]
        yd = s * Y[n, 3] + c * Y[n, 4]
        rates = (xd, yd, Y[n, 5])
        V = 0.0
        for i in range(3):
            e_lift = eta[i] - ref[0, i]
            e = _wrap(e_lift) if i == 2 else e_lift
            th = theta[i]
            out[n, i] = ref[0, i]
            out[n, 3 + i] = e
            out[n, 6 + i] = tau[i]
            out[n, 9 + i] = th
            out[n, 12 + i] = th - k2 * e_lift
            sv[i] = math.atan(e) + th + rates[i] - ref[1, i]
            V += e * math.atan(e) - 0.5 * math.log1p(e * e)
            V += th * math.tan(th) + math.log(math.cos(th))
        # 1/2 s^T M_eta s = 1/2 (J^T s)^T M (J^T s)
        b0, b1, b2 = c * sv[0] + s * sv[1], -s * sv[0] + c * sv[1], sv[2]
        m0, m1, m2 = _mv(p, P_MC, b0, b1, b2)
        out[n, 15] = V + 0.5 * (b0 * m0 + b1 * m1 + b2 * m2)
