"""Solve time per tick of the readable and the compiled thrust allocation (issue 20).

The demand sequence is the PID law's command of one compiled ``realistic-supply-dp`` run
(``--t-final`` s at 10 Hz; the first 20 s saturate the thrusters), replayed through each
allocator from its own state, tick by tick:

* readable: ``QPAllocation.step`` (the QP's set-up in Python and DAQP, warm started) and
  ``PseudoInverseAllocation.step``;
* compiled: the numba ``step`` of :mod:`shiptrack.sim.compiled.blocks.qp_allocation`
  (set-up and the box-QP active set) and of ``pinv_allocation``, called from Python per
  tick (so each time includes numba's dispatch, about a microsecond), and the mean per
  tick of the same calls inside one compiled loop (no dispatch).

Printed: median and p99 per tick (microseconds) after one warm-up pass, and the largest
relative difference between the compiled and the readable commands on the sequence.

Usage: python scripts/bench_allocation.py [--t-final 60] [--repeat 3] [--cost power]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit


@njit(cache=True)
def _replay(fn, taus, params, state, out_cmd, out_state, reps):  # pragma: no cover (numba)
    for _ in range(reps):
        st = state.copy()
        for k in range(taus.shape[0]):
            fn(st, taus[k], 0.1 * k, params, out_cmd, out_state)
            for i in range(st.size):
                st[i] = out_state[i]
    return out_cmd[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cost", default="power", choices=("power", "thrust"))
    args = ap.parse_args(argv)

    import shiptrack
    from shiptrack.control.allocators import PseudoInverseAllocation, QPAllocation
    from shiptrack.sim.compiled.blocks import compiled_form

    sc = shiptrack.load_scenario("realistic-supply-dp", overrides={
        "simulation.t_final": args.t_final, "simulation.engine": "fast",
        "allocation.cost": args.cost})
    taus = np.ascontiguousarray(shiptrack.simulate(sc).tau_command)
    layout = sc.sampled.allocator.layout
    period = sc.sampled.controller.period
    r = len(layout.thrusters)
    print(f"realistic-supply-dp demand, {taus.shape[0]} ticks, {r} thrusters, "
          f"cost = {args.cost!r}; per tick, microseconds")
    for name, block in (("qp", QPAllocation(layout, period, cost=args.cost)),
                        ("pinv", PseudoInverseAllocation(layout, period))):
        times = {"readable": [], "compiled": []}
        cmds = {"readable": [], "compiled": []}
        cf = compiled_form(block)
        out_cmd, out_state = np.empty(2 * r), np.empty(cf.state_size)
        for rep in range(args.repeat + 1):   # the first pass warms up (imports, compiles)
            st = block.initial_state()
            cst = np.asarray(cf.initial_state, float).copy()
            for k, tau in enumerate(taus):
                t0 = time.perf_counter_ns()
                cmd, st = block.step(st, tau, 0.1 * k)
                t1 = time.perf_counter_ns()
                cf.function(cst, tau, 0.1 * k, cf.params, out_cmd, out_state)
                t2 = time.perf_counter_ns()
                cst[:] = out_state
                if rep:
                    times["readable"].append((t1 - t0) / 1e3)
                    times["compiled"].append((t2 - t1) / 1e3)
                if rep == 1:
                    cmds["readable"].append(np.concatenate([cmd.thrust, cmd.angle]))
                    cmds["compiled"].append(out_cmd.copy())
        a, b = np.array(cmds["compiled"]), np.array(cmds["readable"])
        rel = np.max(np.linalg.norm(a - b, axis=1) / np.maximum(np.linalg.norm(b, axis=1),
                                                                 1e-300))
        _replay(cf.function, taus, cf.params, np.asarray(cf.initial_state, float), out_cmd,
                out_state, 1)
        t0 = time.perf_counter()
        _replay(cf.function, taus, cf.params, np.asarray(cf.initial_state, float), out_cmd,
                out_state, args.repeat)
        inner = (time.perf_counter() - t0) / (args.repeat * taus.shape[0]) * 1e6
        for kind in ("readable", "compiled"):
            v = np.array(times[kind])
            print(f"{name:5s} {kind:9s} median {np.median(v):8.2f}  p99 "
                  f"{np.percentile(v, 99):8.2f}")
        print(f"{name:5s} compiled inside a compiled loop: mean {inner:.2f}; "
              f"largest relative difference compiled - readable commands {rel:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
