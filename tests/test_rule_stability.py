"""The bandwidth rule's gains are stable with a margin under the thrusters' lag and the
sample delay, on every built-in sampled scenario (issue 18, item 2).

Independent of ``shiptrack.control.tuning``'s code: the closed loop of PD and PID
per axis, with the nominal diagonal ``m = M_ii``, ``d = D_ii`` (surge is exactly
decoupled), is written out here from the law's gains (the ones the scenario
builds), the scenario's first-order thruster lag ``T`` and its period ``h``:

``x' = u``, ``m u' = -d u + f``, ``T f' = c_delayed - f``, ``z' = x`` (PID),
``c = m a + d u`` (computed torque), ``a = -kd u - kp x - ki z``,

about rest.  Two forms of the delay:

* continuous, ``c_delayed = Pade_2(h) c`` (second-order Pade of ``e^{-s h}``);
* exact discrete: the plant and lag discretised exactly under a zero-order hold
  (``expm`` of the augmented matrix), the integral by explicit Euler as the loop
  does, and the command applied one tick *after* the state it was computed from (a
  whole tick of delay, on top of the hold; the loop itself has only the hold).

Each must decay at a rate of at least ``DECAY_FRACTION * omega_b`` at the rule's gains
and stay stable with the loop gain (the whole command ``c``, feed-forward included)
multiplied by :data:`GAIN_MARGIN`.  Not 2 (6 dB): on a heavily damped axis (monohull
sway, ``d/m = 0.83 1/s`` above the rule's ``kd``) computed torque cancels more damping
than its velocity feedback adds back, ``m kd - d < 0``, and a gain ``g`` on the command
leaves the damping ``d + g (m kd - d)``, positive only for ``g < d / (d - m kd)``
(1.75 there).  The old rule (surge at 1 rad/s, no lag or sample cap) fails the same check, which is
what the issue measured.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from shiptrack import builtin_names, load_scenario

#: The least decay rate required, as a fraction of the axis's bandwidth.
DECAY_FRACTION = 0.3
#: The loop gain the loop must survive (3.5 dB of gain margin; see the module text).
GAIN_MARGIN = 1.5
#: Axes held to a smaller margin, each for a stated reason. realistic-osv-dp's yaw: MSS
#: osv.m's yaw time constant T6 = 1 s makes d/m = 1 1/s, so computed torque cancels far more
#: damping than the rule's kd (0.36 1/s for PID) adds back, and a gain g on the command keeps
#: the damping positive only for g < d / (d - m kd) = 1.56 (the module text), less with the
#: assumed 1 s shaft lag: PID is unstable at 1.4 there (measured), stable at 1.3.
REDUCED_MARGIN = {("realistic-osv-dp", 2): 1.3}


def _sampled_scenarios() -> list[str]:
    """The sampled built-ins a PD/PID can fly: not those of an underactuated vessel
    (controller.type = "los", which refuses every fully actuated law)."""
    return [n for n in builtin_names() if (sc := load_scenario(n)).sampled is not None
            and sc.config["controller.type"] != "los"]


def _continuous(m, d, T, h, kp, kd, ki, gain=1.0):
    """State matrix of [x, u, f, z, p1, p2] (p: the Pade states of the delay)."""
    K = gain * np.array([-m * kp, -m * kd + d, 0.0, -m * ki])  # c on [x, u, f, z]
    a2, a1 = h * h / 12.0, h / 2.0
    # (a2 s^2 - a1 s + 1) / (a2 s^2 + a1 s + 1) = 1 + (-2 a1 s) / (a2 s^2 + a1 s + 1)
    Ap = np.array([[0.0, 1.0], [-1.0 / a2, -a1 / a2]])
    Bp = np.array([0.0, 1.0])
    Cp = np.array([0.0, -2.0 * a1 / a2])
    A = np.zeros((6, 6))
    A[0, 1] = 1.0
    A[1, 1], A[1, 2] = -d / m, 1.0 / m
    A[3, 0] = 1.0
    A[4:6, 0:4] = np.outer(Bp, K)
    A[4:6, 4:6] = Ap
    A[2, 0:4] = K / T
    A[2, 2] -= 1.0 / T
    A[2, 4:6] = Cp / T
    return A


def _discrete(m, d, T, h, kp, kd, ki, gain=1.0):
    """Transition matrix of [x, u, f, z, c_held] over one tick, a whole tick of delay."""
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -d / m, 1.0 / m], [0.0, 0.0, -1.0 / T]])
    Bc = np.array([0.0, 0.0, 1.0 / T])
    E = sla.expm(np.block([[Ac, Bc[:, None]], [np.zeros((1, 4))]]) * h)
    Phi, Gam = E[:3, :3], E[:3, 3]
    A = np.zeros((5, 5))
    A[:3, :3] = Phi
    A[:3, 4] = Gam
    A[3, 0], A[3, 3] = h, 1.0
    A[4, :3] = gain * np.array([-m * kp, -m * kd + d, 0.0])
    A[4, 3] = -gain * m * ki
    return A


def _decay(kind, m, d, T, h, kp, kd, ki, gain=1.0):
    """(continuous decay rate, discrete decay rate), 1/s (negative: unstable)."""
    A = _continuous(m, d, T, h, kp, kd, ki, gain)
    Ad = _discrete(m, d, T, h, kp, kd, ki, gain)
    if kind == "pd":  # no integral state
        A = np.delete(np.delete(A, 3, 0), 3, 1)
        Ad = np.delete(np.delete(Ad, 3, 0), 3, 1)
    rate_c = -np.linalg.eigvals(A).real.max()
    rate_d = -np.log(np.abs(np.linalg.eigvals(Ad)).max()) / h
    return rate_c, rate_d


#: The built-in sampled scenarios (a new one fails the next test until it is added here).
SAMPLED = ("realistic-monohull", "realistic-cybership2", "realistic-cybership2-rudder",
           "realistic-supply-dp",
           "realistic-supply-azimuth-dp", "realistic-osv-dp", "dp-box", "survey-lawnmower")


def test_every_builtin_sampled_scenario_is_checked():
    assert set(SAMPLED) == set(_sampled_scenarios())


@pytest.mark.parametrize("kind", ["pd", "pid"])
@pytest.mark.parametrize("name", SAMPLED)
def test_rule_gains_are_stable_with_a_margin(name, kind):
    sc = load_scenario(name, {"controller.type": kind, "controller.tuning": "bandwidth"})
    ctrl = sc.sampled.controller
    law, h = ctrl.law, ctrl.period
    # the per-axis lag the rule sees: [actuators], or a thruster layout's slowest shaft
    lag = np.broadcast_to(np.asarray(sc.config["actuators.time_constant"], dtype=float), 3)
    omega_b = np.asarray(sc.config["controller.bandwidth"], dtype=float)
    M, D = np.asarray(law.vessel.M), np.asarray(law.vessel.D)
    ki = law.ki if kind == "pid" else np.zeros(3)
    for i in range(3):
        args = (M[i, i], D[i, i], float(lag[i]), h,
                float(law.kp[i]), float(law.kd[i]), float(ki[i]))
        rate_c, rate_d = _decay(kind, *args)
        assert rate_c >= DECAY_FRACTION * omega_b[i], (i, rate_c, omega_b[i])
        assert rate_d >= DECAY_FRACTION * omega_b[i], (i, rate_d, omega_b[i])
        # gain margin: still stable at GAIN_MARGIN times the loop gain
        margin = REDUCED_MARGIN.get((name, i), GAIN_MARGIN)
        assert min(_decay(kind, *args, gain=margin)) > 0, i
        if margin < GAIN_MARGIN:   # the stated reason: computed torque's damping bound
            m_kd, d = M[i, i] * law.kd[i], D[i, i]
            assert m_kd < d and d / (d - m_kd) < GAIN_MARGIN + 0.1, (i, d / (d - m_kd))


def test_the_old_rule_fails_the_same_check():
    """Surge of realistic-monohull at the old 1 rad/s: PID unstable with the lag and delay."""
    sc = load_scenario("realistic-monohull")
    M, D = np.asarray(sc.vessel.M), np.asarray(sc.vessel.D)
    w = 1.0
    rate_c, rate_d = _decay("pid", M[0, 0], D[0, 0], 1.0, 0.1, 3 * w**2, 3 * w, w**3)
    assert rate_c < 0 and rate_d < 0
