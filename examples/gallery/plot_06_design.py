"""
Designing k2
============

:func:`shiptrack.studies.design.design` (``shiptrack design``) puts the certified range
of ``k2``, the measured stability threshold and a tuned gain side by side, and checks the
tuned gain on seeds the tuning never saw (``docs/design.md``). The default design runs
thousands of seconds of simulation; this quick form uses 15 s runs, 2 tuning seeds,
3 held-out seeds, 3 gains on the coarse grid and the scenario's own controller rate.
"""

from shiptrack.studies.design import DesignOptions, design

d = design("realistic-monohull",
           {"simulation.t_final": 15.0, "report.transient": 5.0},
           options=DesignOptions(tuning_seeds=2, held_out_seeds=3, grid=3, rates=1))
print("certified k2 <=", f"{d['certified_k2_max']:.4g}", "(nominal continuous loop)")
print("empirical k2 <=", f"{d['empirical_k2_max']:.4g}", f"({d['empirical']['source']})")
print("recommended k2 =", f"{d['recommended_k2']:.4g}")

# %%
# The cost of every gain evaluated (the coarse grid, then the refinement), with the
# thresholds: the recommendation lies inside both.

import matplotlib.pyplot as plt

ev = sorted(d["evaluations"], key=lambda e: abs(e["k2"]))
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
ax.plot([abs(e["k2"]) for e in ev], [e["cost"]["mean"] for e in ev], "o-", label="cost")
for value, style, name in ((d["certified_k2_max"], "--", "certified"),
                           (d["empirical_k2_max"], ":", "empirical threshold"),
                           (d["recommended_k2"], "-", "recommended")):
    ax.axvline(abs(value), ls=style, color="k", lw=1, label=name)
ax.set(xscale="log", xlabel="|k2| (1/s)", ylabel="design cost J (-)")
ax.legend()
