"""Loops and engines (floor 4).

The continuous and sampled-data loops, results, the compiled path;
:mod:`shiptrack.sim.engine` chooses between them.
"""
