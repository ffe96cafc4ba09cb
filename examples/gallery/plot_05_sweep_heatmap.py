"""
A sweep and its heat map
========================

:mod:`shiptrack.sweep` runs a grid of scenario keys, each point at several seeds, and
stores one row per run (``docs/sweeps.md``). This is the page's runnable example: ``k2``
by GNSS noise on the realistic monohull, 10 s runs, 3 seeds per point (12 runs).

The sweep's worker processes start by importing the main script (multiprocessing's
"spawn"), so a script that runs a sweep guards its top level with
``if __name__ == "__main__":``; each cell below does.
"""

import tempfile
from pathlib import Path

import shiptrack.sweep

spec = {
    "base": "realistic-monohull",
    "seeds": 3,
    "metrics": ["rms_e", "peak_tau", "time_saturated"],
    "set": {"simulation.t_final": 10.0, "report.transient": 2.0},
    "grid": {"controller.k2": [-1.5, -3.0], "gnss.noise_std": [0.05, 0.5]},
}
if __name__ == "__main__":
    out = Path(tempfile.mkdtemp()) / "sweep"
    info = shiptrack.sweep.run(spec, out, workers=1, progress=False)
    print(info["runs"], "runs,", info["failed"], "failed")
    df = shiptrack.sweep.load(out)
    print(df.groupby(["controller.k2", "gnss.noise_std"])["rms_e_x_m"].mean())

# %%
# ``shiptrack sweep-report`` (here :func:`shiptrack.sweep.report`) writes the statistics
# per point with bootstrap intervals and a heat map per metric. Each panel's colour
# scale is set by the resolution of its intervals, so a panel whose means do not differ
# resolvably shows one colour and says so in its title.

import matplotlib.image as mpimg
import matplotlib.pyplot as plt

if __name__ == "__main__":
    rep = shiptrack.sweep.report(out, metrics=["rms_e"])
    print(rep["markdown"])
    png = next(p for p in rep["files"] if Path(p).suffix == ".png")
    fig, ax = plt.subplots(figsize=(11, 3.9), layout="constrained")
    ax.imshow(mpimg.imread(png))
    ax.set_axis_off()
