"""
An animation of a run
=====================

``result.animate()`` draws the run top-down, north up and east right: the hull to the
vessel's length and beam at its heading, the reference as a dashed ghost hull, the
track so far, the applied force as arrows on the hull and the time
(``docs/animation.md``). ``shiptrack animate RUN_DIR --out run.gif`` (or ``.mp4`` with
the ``animation`` extra) writes the same frames from a run folder.

Here ``realistic-monohull`` runs for 40 s of its 200 s, and the animation shows it at
ten times real time, 10 frames per second: 41 frames.
"""

import shiptrack

scenario = shiptrack.load_scenario("realistic-monohull", {"simulation.t_final": 40.0})
result = shiptrack.simulate(scenario)
anim = result.animate(fps=10, speed=10)

# %%
# sphinx-gallery embeds the returned animation as an HTML player below (in a notebook,
# the object shows itself inline). The frames are decimated to the stated rate: frame
# ``i`` shows the run at ``t0 + i * speed / fps``.

anim  # noqa: B018 (the last expression: shown as the player)
