"""
Comparing controllers on the same seeds
=======================================

:func:`shiptrack.studies.compare.compare` runs several controllers on one scenario
with the same noise and disturbance seeds, the API of ``shiptrack compare``. The full
comparison of ``docs/comparison.md`` runs 200 s at many seeds; this one is a quick form:
20 s runs, 2 seeds, three controllers.
"""

from shiptrack.studies.compare import compare

cmp = compare("realistic-monohull", ["atan-output", "passive-pd", "ekf-pd"], seeds=2,
              overrides={"simulation.t_final": 20.0, "report.transient": 5.0},
              figures=False)
rows = cmp.rows
print(rows[["controller", "seed", "status", "rms_e_x_m", "rms_e_y_m", "rms_e_psi_rad"]])

# %%
# The mean over the seeds, per controller (RMS error after ``report.transient``):

import matplotlib.pyplot as plt

means = rows.groupby("controller", sort=False)[["rms_e_x_m", "rms_e_y_m"]].mean()
ax = means.plot.bar(figsize=(6, 3.5), rot=0)
ax.set(ylabel="RMS error after 5 s (m)", xlabel="")
ax.legend(["x", "y"])
plt.gcf().set_layout_engine("constrained")

# %%
# On a 20 s run at two seeds these numbers are an illustration, not a verdict:
# ``shiptrack compare`` says whether a difference is resolved (paired differences with
# intervals) and ``docs/comparison.md`` holds the full study.
