"""Print the 3-DOF reductions of MSS ``osv.m`` and the Python Vehicle Simulator's ``otter.py``.

Recomputes, from the parameters those files print, every number that
``src/shiptrack/vessels/osv.toml`` and ``otter.toml`` hold: the 6x6 ``M = MRB + MA``
(``MRB = H(r_g)^T MRB_CG H(r_g)``, MSS ``rbody.m``; ``H(r) = [[I, S(r)^T], [0, I]]``,
``Hmtrx``), its rows and columns 1, 2, 6 (surge, sway, yaw), the damping the files keep,
and the thrusters' coefficients in the vessel format's units (N/RPM^2, RPM) with the
assumed torque coefficients (``K_Q = K_T D k_Q/k_T``, ``k_T = 0.45``, ``k_Q/k_T = 0.133``,
``D = (K_T/(rho k_T))^(1/4)``, as ``supply-vessel-dp.toml``).  The sources were read as
references (MSS commit 736a3d1, PythonVehicleSimulator commit c717e07); this is written
afresh.  Usage::

    python scripts/reduce_mss_models.py
"""

from __future__ import annotations

import math

import numpy as np

KEEP = [0, 1, 5]          # surge, sway, yaw of the 6-DOF [u, v, w, p, q, r]
RHO = 1025.0


def skew(r):
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def h_matrix(r):
    h = np.eye(6)
    h[0:3, 3:6] = skew(r).T
    return h


def rigid_body(m_translation, inertia_cg, r_g):
    mrb_cg = np.zeros((6, 6))
    mrb_cg[:3, :3] = m_translation * np.eye(3)
    mrb_cg[3:, 3:] = inertia_cg
    return h_matrix(r_g).T @ mrb_cg @ h_matrix(r_g)


def torque_coefficient(k_rpm2):
    """Assumed K_Q (N m/RPM^2) for a thrust coefficient K_T (N/RPM^2)."""
    diameter = (3600.0 * k_rpm2 / (RHO * 0.45)) ** 0.25
    return k_rpm2 * diameter * 0.133, diameter


def osv():
    L, B, T, cb = 83.0, 18.0, 5.0, 0.65
    nabla = cb * L * B * T
    m = RHO * nabla
    r_g = np.array([-4.5, 0.0, -1.2])
    inertia = m * np.diag([(0.35 * B) ** 2, (0.25 * L) ** 2, (0.25 * L) ** 2])
    MA = 1e9 * np.array([
        [0.0006, 0, 0, 0, 0, 0],
        [0, 0.0020, 0, 0.0031, 0, -0.0091],
        [0, 0, 0.0083, 0, 0.0907, 0],
        [0, 0.0031, 0, 0.0748, 0, -0.1127],
        [0, 0, 0.0907, 0, 3.9875, 0],
        [0, -0.0091, 0, -0.1127, 0, 1.2416]])
    M = rigid_body(m, inertia, r_g) + MA
    a11 = 2.7 * RHO * nabla ** (5 / 3) / L ** 2          # addedMassSurge.m
    D = np.diag([(m + a11) / 100.0, M[1, 1] / 100.0, M[5, 5] / 1.0])
    print(f"OSV: nabla = {nabla} m^3, m = {m} kg, A11 = {a11} kg")
    print("M (surge, sway, yaw) =", repr(M[np.ix_(KEEP, KEEP)]))
    print("D =", repr(D))
    for name, k_max, n_max in (("tunnel", 300e3, 140.0), ("azimuth 1", 420e3, 150.0),
                               ("azimuth 2", 655e3, 200.0)):
        k = k_max / n_max ** 2
        kq, d = torque_coefficient(k)
        print(f"  {name}: kt = {k!r} N/RPM^2, kq = {kq!r} N m/RPM^2 (D = {d:.3f} m)")


def otter():
    g, m, mp, L, B = 9.81, 55.0, 25.0, 2.0, 1.08
    r_p = np.array([0.05, 0.0, -0.35])
    r_g = (m * np.array([0.2, 0.0, -0.2]) + mp * r_p) / (m + mp)
    ig = (m * np.diag([(0.4 * B) ** 2, (0.25 * L) ** 2, (0.25 * L) ** 2])
          - m * skew(r_g) @ skew(r_g) - mp * skew(r_p) @ skew(r_p))
    MRB = rigid_body(m + mp, ig, r_g)
    MA = -np.diag([-0.1 * m, -1.5 * m, -1.0 * m, -0.2 * ig[0, 0], -0.8 * ig[1, 1],
                   -1.7 * ig[2, 2]])
    M = MRB + MA
    print(f"Otter: r_g = {r_g}, Ig_zz = {ig[2, 2]!r}, MRB66 = {MRB[5, 5]!r}, "
          f"Nrdot = {-MA[5, 5]!r}")
    print("M (surge, sway, yaw) =", repr(M[np.ix_(KEEP, KEEP)]))
    u_max = 6 * 0.5144
    print(f"  Xu = {-24.4 * g / u_max!r}, Yv = {-M[1, 1]!r}, Nr = {-M[5, 5]!r}, "
          f"N|r|r = {-10 * M[5, 5]!r}")
    k_pos, k_neg = 0.02216 / 2, 0.01289 / 2          # N/(rad/s)^2
    n_max = math.sqrt(0.5 * 24.4 * g / k_pos)
    n_min = math.sqrt(0.5 * 13.6 * g / k_neg)
    per_rpm2 = (2 * math.pi / 60) ** 2
    kq, d = torque_coefficient(k_pos * per_rpm2)
    print(f"  kt_forward = {k_pos * per_rpm2!r}, kt_reverse = {k_neg * per_rpm2!r} N/RPM^2, "
          f"max_rpm = {n_max * 60 / (2 * math.pi)!r}, min_rpm = {n_min * 60 / (2 * math.pi)!r}, "
          f"kq = {kq!r} (D = {d:.3f} m)")


if __name__ == "__main__":
    np.set_printoptions(precision=17, linewidth=120)
    osv()
    otter()
