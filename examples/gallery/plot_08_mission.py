"""
A mission: waypoints, a smooth path and its speed profile
=========================================================

A ``[mission]`` table turns waypoints into the scenario's reference: straight legs
joined by turns whose curvature is a smooth bump, flown at a cruise speed limited by
the lateral and longitudinal acceleration limits (``docs/missions.md``). Every
tracking law flies it unchanged. Here the monohull of ``survey-lawnmower`` (with its
sea state and sensors) flies a short three-leg course at 2 m/s.
"""

import numpy as np

import shiptrack
from shiptrack.sim.plotting import PlotData, cross_track_figure

course = {
    "mission.waypoints": [[0.0, 0.0], [160.0, 0.0], [160.0, 80.0], [0.0, 80.0]],
    "simulation.t_final": 240.0,
}
scenario = shiptrack.load_scenario("survey-lawnmower", course)
result = shiptrack.simulate(scenario)
print(result.status.value, "on the", result.stats["engine"], "engine")

# %%
# The reference is a table built once from the waypoints; its speed never exceeds the
# cruise speed, and in the turns it is held to ``sqrt(lateral_accel * turn_radius)``.

t = np.linspace(0.0, 240.0, 2401)
_, eta_d_dot, eta_d_ddot = scenario.reference.evaluate_many(t)
speed = np.hypot(eta_d_dot[:, 0], eta_d_dot[:, 1])
print(f"reference speed: max {speed.max():.3f} m/s; "
      f"acceleration: max {np.hypot(eta_d_ddot[:, 0], eta_d_ddot[:, 1]).max():.3f} m/s^2")

# %%
# The track figure shows the waypoints, the path and the switching points (where a turn
# starts or ends):

fig = result.plot("track")

# %%
# The cross-track error, one panel per leg:

fig = cross_track_figure(PlotData.of(result))
