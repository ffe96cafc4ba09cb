"""The metric registry against hand-computed cases (issue 10)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import shiptrack
from shiptrack.sim import metrics


def _fake(t, e, tau, command=None, stats=None, signals=None, nu=None, transient=0.0):
    report = SimpleNamespace(settle_position=0.05, settle_heading=0.01, transient=transient)
    out = SimpleNamespace(t=t, e=e, tau=tau, nu=np.zeros_like(e) if nu is None else nu,
                          stats=stats or {}, scenario=SimpleNamespace(report=report),
                          signals=signals or {})
    if command is not None:
        out.tau_command = command
    return out


T = 10.0
t = np.linspace(0.0, T, 100_001)
decay = np.exp(-t)


def test_integral_metrics_of_a_known_exponential():
    """e = exp(-t) on every axis: IAE = 1 - e^-T, ISE = (1 - e^-2T)/2, ITAE = 1 - (1+T)e^-T."""
    e = np.column_stack([decay, 2 * decay, -decay])
    m = metrics.evaluate(_fake(t, e, np.zeros((t.size, 3))))
    iae = 1 - math.exp(-T)
    assert m["iae_x_m_s"] == pytest.approx(iae, rel=1e-8)
    assert m["iae_y_m_s"] == pytest.approx(2 * iae, rel=1e-8)
    assert m["iae_psi_rad_s"] == pytest.approx(iae, rel=1e-8)
    assert m["ise_x_m2_s"] == pytest.approx((1 - math.exp(-2 * T)) / 2, rel=1e-8)
    assert m["itae_x_m_s2"] == pytest.approx(1 - (1 + T) * math.exp(-T), rel=1e-7)
    # Settling into 0.05 m: exp(-t) = 0.05 at t = ln 20; 0.01 rad at ln 100.
    assert m["settling_time_x_s"] == pytest.approx(math.log(20), abs=2e-4)
    assert m["settling_time_y_s"] == pytest.approx(math.log(40), abs=2e-4)
    assert m["settling_time_psi_s"] == pytest.approx(math.log(100), abs=2e-4)
    assert m["rms_e_x_m"] == pytest.approx(math.sqrt((1 - math.exp(-2 * T)) / (2 * T)),
                                           rel=1e-3)


def test_force_metrics_of_a_sine():
    """tau = A sin t over one period: peak A, RMS A/sqrt 2, energy A^2 pi, TV 4A."""
    tt = np.linspace(0.0, 2 * np.pi, 200_001)
    amp = np.array([2e5, 5e4, 1e6])
    tau = np.sin(tt)[:, None] * amp
    m = metrics.evaluate(_fake(tt, np.zeros_like(tau), tau,
                               stats={"time_saturated": [1.5, 0.0, 2.0]}))
    assert m["peak_tau_u_N"] == pytest.approx(2e5, rel=1e-9)
    assert m["rms_tau_r_N_m"] == pytest.approx(1e6 / math.sqrt(2), rel=1e-4)
    assert m["energy_tau_v_N2_s"] == pytest.approx(5e4**2 * math.pi, rel=1e-8)
    assert m["tv_command_u_N"] == pytest.approx(4 * 2e5, rel=1e-8)
    assert m["time_saturated_u_s"] == 1.5 and m["time_saturated_r_s"] == 2.0


def test_total_variation_reads_the_command_not_the_applied_force():
    tt = np.linspace(0, 1, 11)
    applied = np.zeros((11, 3))
    command = np.zeros((11, 3))
    command[::2, 0] = 1.0  # 1, 0, 1, 0, ...: 10 jumps of 1
    m = metrics.evaluate(_fake(tt, np.zeros((11, 3)), applied, command=command))
    assert m["tv_command_u_N"] == 10.0 and m["peak_tau_u_N"] == 0.0


def test_velocity_estimation_error_and_its_absence():
    nu = np.column_stack([np.ones_like(t), np.zeros_like(t), np.zeros_like(t)])
    nu_hat = nu + np.array([0.1, -0.2, 0.0])
    m = metrics.evaluate(_fake(t, np.zeros((t.size, 3)), np.zeros((t.size, 3)), nu=nu,
                               signals={"estimate.nu": nu_hat}))
    assert m["rms_nu_error_u_m_per_s"] == pytest.approx(0.1)
    assert m["rms_nu_error_v_m_per_s"] == pytest.approx(0.2)
    m = metrics.evaluate(_fake(t, np.zeros((t.size, 3)), np.zeros((t.size, 3))))
    assert m["rms_nu_error_u_m_per_s"] is None  # no observer: undefined, not zero


def test_every_column_has_a_unit_and_summary_carries_them():
    cols = metrics.names()
    # one column per axis: three for the per-axis metrics, one for a total (energy, J)
    assert len(cols) == len(set(cols)) == sum(len(m.axes) for m in metrics.METRICS.values())
    assert metrics.unit_of("energy_total_J") == "J"
    assert metrics.unit_of("iae_psi_rad_s") == "rad s"
    with pytest.raises(KeyError, match="not a metric column"):
        metrics.unit_of("nope")
    with pytest.raises(ValueError, match="unknown metric"):
        metrics.evaluate(None, ["nope"])
    r = shiptrack.simulate(shiptrack.load_scenario("paper-fig1", {"simulation.t_final": 10.0}))
    summary = shiptrack.summarize(r)
    assert set(summary["metrics"]) == set(cols)
    assert summary["metrics"]["settling_time_x_s"] == pytest.approx(
        summary["settling_time_s"]["x"])
    # The sampled loop gives the same columns; its saturation time is the loop's own.
    s = shiptrack.simulate(shiptrack.load_scenario("realistic-monohull", {
        "simulation.t_final": 20.0, "simulation.engine": "fast"}))
    ms = shiptrack.summarize(s)["metrics"]
    assert set(ms) == set(cols)
    assert ms["time_saturated_u_s"] == pytest.approx(float(s.stats["time_saturated"][0]))


def test_late_force_metrics_read_the_error_window_and_peak_tau_the_whole_run():
    """Force after the transient (as rms_e), and the whole-run peak beside it (issue 18)."""
    tt = np.linspace(0.0, 10.0, 101)
    tau = np.zeros((tt.size, 3))
    tau[:, 0] = np.where(tt < 5.0, 10.0, 3.0)  # a 10 N start, then 3 N
    tau[:, 2] = np.where(tt < 5.0, -4.0, 2.0)
    m = metrics.evaluate(_fake(tt, np.zeros_like(tau), tau, transient=5.0))
    assert m["peak_tau_u_N"] == 10.0 and m["peak_tau_late_u_N"] == 3.0
    assert m["rms_tau_late_u_N"] == pytest.approx(3.0) and m["rms_tau_late_r_N_m"] == \
        pytest.approx(2.0)
    assert m["tv_command_u_N"] == pytest.approx(7.0) and m["tv_command_late_u_N"] == 0.0
    assert m["rms_tau_u_N"] == pytest.approx(math.sqrt((50 * 100 + 51 * 9) / 101))
    # A transient past the end leaves the late window empty: undefined, not zero.
    m = metrics.evaluate(_fake(tt, np.zeros_like(tau), tau, transient=20.0))
    assert m["rms_tau_late_u_N"] is None and m["tv_command_late_u_N"] is None
    assert metrics.window_of("rms_e_x_m") == metrics.window_of("rms_tau_late_v_N") == "late"
    assert metrics.window_of("peak_tau_u_N") == metrics.window_of("iae_x_m_s") == "run"
    assert metrics.unit_of("rms_tau_late_r_N_m") == "N m"  # shown with a space
    assert "rms_tau_r_N_m" in metrics.names()  # the column keeps its name
    with pytest.raises(ValueError, match="window must be one of late, run"):
        metrics.Metric("x", ("m",) * 3, "x", lambda c: c, window="transient")


def test_thruster_metrics_are_nan_without_a_layout_and_read_the_run_with_one():
    """By hand on a two-tick fake run: RMS of demand minus allocated and delivered."""
    from shiptrack.sim.result import Status

    t = np.array([0.0, 0.1])
    cmd = np.array([[3.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    run = SimpleNamespace(t=t, e=np.zeros((2, 3)), tau=cmd * 0.5, tau_command=cmd,
                          nu=np.zeros((2, 3)), status=Status.OK, stats={}, signals={})
    m = metrics.evaluate(run, ["rms_alloc_error", "energy", "time_at_limit"])
    assert all(v is None for v in m.values())
    run.thrusters = {"tau_allocated": cmd * 0.0}
    run.stats = {"energy": np.array([1.0, 2.5]), "time_at_limit": np.array([0.1, 0.0])}
    m = metrics.evaluate(run, ["rms_alloc_error", "rms_delivery_error", "energy",
                               "time_at_limit"])
    assert m["rms_alloc_error_u_N"] == pytest.approx(np.sqrt(9 / 2))
    assert m["rms_alloc_error_v_N"] == pytest.approx(np.sqrt(16 / 2))
    assert m["rms_delivery_error_v_N"] == pytest.approx(np.sqrt(4 / 2))
    assert m["rms_alloc_error_r_N_m"] == 0.0
    assert m["energy_total_J"] == 3.5 and m["time_at_limit_max_s"] == 0.1
