"""
Figure 1 of the paper, reproduced
=================================

The built-in scenario ``paper-fig1`` is the paper's first simulation, with its errata
corrected (``docs/paper-errata.md``): the 32 m monohull, output feedback (position and
heading only, the velocities rebuilt by the filter), ``k2 = -3e6``, 60 s. The tracking
errors ``e = eta - eta_d`` converge to zero within seconds.
"""

import shiptrack

scenario = shiptrack.load_scenario("paper-fig1")
result = shiptrack.simulate(scenario)
print(result)

# %%
# The errors, in the style of the paper's Figure 1 (heading on its own axis, radians):

fig = result.plot("errors")

# %%
# The figures of merit that ``shiptrack run`` writes to ``summary.json``: the final
# error is far below a millimetre, and each axis settles within seconds.

summary = shiptrack.summarize(result)
print("settling time (s):", summary["settling_time_s"])
e_end = result.e[-1]
print(f"final error: x {e_end[0]:.1e} m, y {e_end[1]:.1e} m, psi {e_end[2]:.1e} rad")
assert result.success and abs(e_end).max() < 1e-3

# %%
# The commanded forces, with the thrust limits where the scenario has them:

fig = result.plot("controls")
