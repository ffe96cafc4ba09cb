"""
A realistic run: sampled control, sensors, thrusters and the sea
================================================================

``realistic-monohull`` runs the same law as a sampled-data controller at 10 Hz with
noisy GNSS and compass readings, thrust limits and rate limits, current, wind and waves,
and a plant whose model differs from the controller's (``docs/realism.md``). Here it
runs for 60 s of its 200 s (``--set simulation.t_final=60`` on the command line).
"""

import shiptrack

scenario = shiptrack.load_scenario("realistic-monohull", {"simulation.t_final": 60.0})
result = shiptrack.simulate(scenario)
print(result.status.value, "on the", result.stats["engine"], "engine")

# %%
# The errors do not vanish as in Figure 1: after the transient they stay in a band set
# by the waves, the wind, the sensor noise and the thrust limits
# (``docs/robustness.md`` measures it over seeds).

fig = result.plot("errors")
rms = result.rms_error(30.0)
print("RMS error after 30 s: x {:.2f} m, y {:.2f} m, psi {:.3f} rad".format(*rms))

# %%
# The track in the horizontal plane, against the reference:

fig = result.plot("track")

# %%
# Every signal is a labelled column with its unit:

df = result.to_pandas()
print(df[["x", "y", "psi", "tau_u", "tau_r"]].describe().loc[["mean", "min", "max"]])
print({k: df.attrs["units"][k] for k in ("x", "psi", "tau_u", "tau_r")})
