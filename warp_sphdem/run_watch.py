"""The run warnings: what a run reports at its end without failing (``summary.json``'s ``warnings``, printed
to stderr; the status stays "completed").

- a PPE solve that ended unconverged (``cg_unconverged_steps`` > 0 in the water solver's statistics);
- a neighbour list that reached ``LIST_FILL_WARN`` of its capacity (the DEM contact list against
  ``soil.contact_capacity``, the water list against ``water.neighbor_capacity``): every list build on
  the device records the longest list from that fill up, read at every output frame;
- a ``water.ppe_tolerance`` below the float32 floor of the pressure solve (``PPE_FLOAT32_FLOOR``).

With ``time.stop_on_warning`` the first frame where one holds stops the run instead (``WarningStop``).
"""

from __future__ import annotations

from warp_sphdem.solvers.base import LIST_FILL_WARN

__all__ = ["LIST_FILL_WARN", "PPE_FLOAT32_FLOOR", "LIST_KEYS", "RunWatch", "WarningStop"]

# float32 pressure solves: the true relative residual |b - K p| / |b| stays near 2e-6 however far the
# CG's recursive residual falls (docs/extremes.md); a tolerance below this floor is warned of
PPE_FLOAT32_FLOOR = 1e-6

# the list each solver's list_fill() measures, named by the scene key that sets its capacity
LIST_KEYS = {"soil": "soil.contact_capacity", "water": "water.neighbor_capacity"}


class WarningStop(RuntimeError):
    """A run warning held with ``time.stop_on_warning`` on."""


class RunWatch:
    """The run warnings: PPE solves that ended unconverged (the water solver's cumulative
    ``cg_unconverged_steps``, which travels with a checkpoint) and the longest neighbour list of each solver
    that has one (``list_fill()``: the peak of every build on the device), read at each output frame against
    ``LIST_FILL_WARN`` of its capacity."""

    def __init__(self, sim):
        self.sim = sim
        self.fill = {}  # solver name -> [longest list seen, capacity, step, time]

    def observe(self, sim):
        for name, s in sim.solvers.items():
            fill = s.list_fill()
            if fill is None:
                continue
            n, cap = fill
            cur = self.fill.get(name)
            if cur is None or n > cur[0]:
                self.fill[name] = [int(n), int(cap), int(sim.step_count), float(sim.time)]
            else:
                cur[1] = int(cap)  # the capacity of this run (a resumed run may set another)

    def seed(self, report: dict):
        """Start from the peaks of an earlier :meth:`fill_report` (a resumed run's summary.json)."""
        names = {v: k for k, v in LIST_KEYS.items()}
        for key, r in report.items():
            try:
                self.fill[names.get(key, key)] = [int(r["longest"]), int(r["capacity"]), -1, float(r["time"])]
            except (KeyError, TypeError, ValueError):
                continue

    def fill_report(self) -> dict:
        return {LIST_KEYS.get(k, k): {"longest": v[0], "capacity": v[1], "fraction": v[0] / v[1] if v[1] else 0.0,
                                      "time": v[3]} for k, v in self.fill.items()}

    def stop_if_warned(self):
        """Raise ``WarningStop`` where ``time.stop_on_warning`` is on and a warning holds now."""
        sim = self.sim
        if not sim.scene.time.stop_on_warning:
            return
        found = self.warnings()
        if found:
            raise WarningStop(f"time.stop_on_warning: stopped at step {sim.step_count} (t = {sim.time:.6g} s): "
                              f"{found[0]}")

    def warnings(self) -> list:
        out = []
        water = self.sim.solvers.get("water")
        st = water.stats() if water is not None else {}
        bad = int(st.get("cg_unconverged_steps", 0) or 0)
        if bad:
            out.append(f"PPE: {bad} of {st.get('ppe_steps', 0)} pressure solves ended unconverged (relative "
                       f"residual up to {st.get('cg_residual_rel_max', float('nan')):.3g} against "
                       f"water.ppe_tolerance = {st.get('cg_tolerance', float('nan')):.3g}, at "
                       f"water.ppe_max_iterations = {self.sim.scene.water.ppe_max_iterations}): the pressure, "
                       f"hence the flow, is not resolved to the tolerance; raise water.ppe_max_iterations or "
                       f"water.ppe_tolerance")
        tol = float(self.sim.scene.water.ppe_tolerance) if water is not None else 1.0
        if tol < PPE_FLOAT32_FLOOR:
            out.append(f"water.ppe_tolerance: {tol:.3g} is below the float32 floor of the pressure solve (true "
                       f"relative residual about {PPE_FLOAT32_FLOOR:g} and above): the solves stop on a recursive "
                       f"residual the true one does not reach, at more iterations than {PPE_FLOAT32_FLOOR:g} takes "
                       f"for the same pressure")
        for name, (n, cap, step, t) in self.fill.items():
            if cap and n >= LIST_FILL_WARN * cap:
                key = LIST_KEYS.get(name, name)
                out.append(f"{key}: a neighbour list held {n} of {cap} entries ({100.0 * n / cap:.0f} %, "
                           f"warned from {100 * LIST_FILL_WARN:.0f} %) at t = {t:.6g} s; a denser packing "
                           f"overflows it and stops the run: raise {key}")
        return out
