"""
Your own controller, as a plugin
================================

A controller in its own package, registered under the entry-point group
``shiptrack.controllers``, runs in every command: ``controller.type = "my-pd"`` in a
scenario, ``shiptrack compare --controllers my-pd``, a sweep. The example package
``examples/shiptrack-example-pd`` is such a plugin, an earth-frame PD law with model
feed-forward (``docs/plugins.md`` shows it file by file); install it with
``pip install -e examples/shiptrack-example-pd``.
"""

from shiptrack import plugins

print(plugins.installed("controller"))

# %%
# Its parameters are scenario keys like those of the built-in laws, checked the same
# way. Here it replaces the atan law on 60 s of ``realistic-monohull``:

import matplotlib.pyplot as plt

import shiptrack

base = {"simulation.t_final": 60.0}
mine = shiptrack.simulate(shiptrack.load_scenario(
    "realistic-monohull", {**base, "controller.type": "my-pd", "controller.params.omega": 0.15}))
atan = shiptrack.simulate(shiptrack.load_scenario("realistic-monohull", base))
print("my-pd:", mine.status.value, "on the", mine.stats["engine"], "engine")

# %%
# Both on the same seeds (sensor noise, wind, waves): the position error of each.

fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
for name, r in (("my-pd (plugin)", mine), ("atan-output (the paper's law)", atan)):
    ax.plot(r.t, (r.e[:, 0] ** 2 + r.e[:, 1] ** 2) ** 0.5, label=name)
ax.set(xlabel="t (s)", ylabel="position error (m)", yscale="log")
ax.legend()
for name, r in (("my-pd", mine), ("atan-output", atan)):
    print(name, "RMS after 30 s (x, y, psi):", r.rms_error(30.0).round(3))
