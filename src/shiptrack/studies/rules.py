"""The rules a comparison is judged and printed by (``shiptrack compare``, ``docs/comparison.md``,
``docs/robustness.md``).

* **Physical floors** (:data:`FLOORS`).  A difference is given as a percentage of
  the reference's mean only where that mean is above the floor of its unit (1 mm,
  1e-4 rad, 1 N, 1 N m, ...); below it, a percentage says nothing physical (a
  difference of 0.6 m against 7.5e-10 m is "+8e+10 %"), so the difference is
  given as an absolute number with its unit.
* **The effect rule** (:func:`classify`), applied to the unrounded numbers: the
  reference wins when the whole 95 % interval of ``other - reference`` is above
  0 and the mean difference is at least :data:`MIN_EFFECT_PCT` percent of
  ``max(|reference mean|, floor)``; it loses in the mirror case; anything else is
  no clear difference.
* **Printing that keeps the rule's side** (:func:`fmt_pct`, :func:`fmt_signed`):
  a number is printed with as many digits as it needs for its printed value to
  fall on the same side of the rule's threshold as the unrounded value, so a
  0.96 % difference prints "+0.96 %", never "+1.0 %" beside "no clear
  difference", and a reader (or :func:`shiptrack.studies.comparison_doc.check`)
  applying the rule to the printed table reaches the same verdict.
* **Failures** (:func:`failures`): the runs that did not end ``ok`` are counted
  per controller (or per table row), with their status and seed indices; the
  means are over the ok runs only.  Compare and robustness state both.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = ["MIN_EFFECT_PCT", "FLOORS", "floor_of", "floor_text", "relative", "threshold",
           "classify", "fmt", "fmt_signed", "fmt_pct", "Failures", "failures"]

#: Smallest difference the rule calls a win or loss: percent of ``max(|reference mean|, floor)``.
MIN_EFFECT_PCT = 1.0

#: The physical floor of each metric unit: below it a reference value is "about zero".
#: 1 mm of position, 1e-4 rad of heading, 1 N of force, 1 N m of moment; an integral
#: over time takes the floor times one second (m s, m2 s, ...), a velocity the floor
#: per second; 10 ms of time; 1 J of energy (1 N over 1 m: the thruster metrics).
FLOORS: dict[str, float] = {
    "m": 1e-3, "rad": 1e-4, "N": 1.0, "N m": 1.0,
    "m s": 1e-3, "rad s": 1e-4, "m2 s": 1e-6, "rad2 s": 1e-8, "m s2": 1e-3, "rad s2": 1e-4,
    "N2 s": 1.0, "N2 m2 s": 1.0, "m/s": 1e-3, "rad/s": 1e-4, "s": 1e-2, "J": 1.0,
}


def floor_of(unit: str) -> float:
    """The floor of ``unit`` (:data:`FLOORS`).

    Raises
    ------
    KeyError
        Naming the unit and the units that have a floor.
    """
    try:
        return FLOORS[unit]
    except KeyError:
        raise KeyError(f"no physical floor for the unit {unit!r}; units with one: "
                       f"{', '.join(FLOORS)}") from None


def floor_text(unit: str) -> str:
    """The floor as printed: ``"0.001 m"``, ``"1 N m"``."""
    return f"{floor_of(unit):g} {unit}"


def relative(ref_mean: float, unit: str) -> bool:
    """A percentage of ``ref_mean`` is meaningful: ``|ref_mean|`` is above the floor."""
    return math.isfinite(ref_mean) and abs(ref_mean) > floor_of(unit)


def threshold(ref_mean: float, unit: str) -> float:
    """The smallest |difference| the rule counts: ``MIN_EFFECT_PCT % of max(|ref|, floor)``."""
    scale = abs(ref_mean) if relative(ref_mean, unit) else floor_of(unit)
    return MIN_EFFECT_PCT / 100.0 * scale


def classify(lo: float, hi: float, mean: float, ref_mean: float, unit: str) -> str:
    """``"win"``, ``"loss"`` or ``"tie"`` for the reference, from a paired difference.

    Parameters
    ----------
    lo, hi : float
        The 95 % interval of ``other - reference`` (a cost: lower is better);
        equal to ``mean`` for one exact run.
    mean : float
        The mean difference.
    ref_mean : float
        The reference's mean over the same runs.
    unit : str
        The metric's unit (its floor, :data:`FLOORS`).

    Returns
    -------
    str
        ``"win"`` when ``lo > 0`` and ``mean >= threshold(ref_mean, unit)``,
        ``"loss"`` when ``hi < 0`` and ``mean <= -threshold``, else ``"tie"``
        (an undefined interval included).  Unrounded numbers, always.
    """
    if not all(math.isfinite(x) for x in (lo, hi, mean)):
        return "tie"
    need = threshold(ref_mean, unit)
    if lo > 0 and mean >= need:
        return "win"
    if hi < 0 and mean <= -need:
        return "loss"
    return "tie"


# --------------------------------------------------------------------------- printing


def fmt(x: float) -> str:
    """A number as the tables print it (4 significant digits; "nan" for undefined)."""
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def _same_side(text: str, x: float, at: float) -> bool:
    return (abs(float(text)) >= at) == (abs(x) >= at)


def fmt_signed(x: float, at: float | None = None) -> str:
    """A difference with its sign, 4 significant digits or, with ``at``, as many as it
    takes for ``|printed| >= at`` to hold exactly when ``|x| >= at`` does."""
    if not math.isfinite(x):
        return "nan"
    digits = 4
    text = f"{x:+.{digits}g}"
    while at is not None and not _same_side(text, x, at) and digits < 17:
        digits += 1
        text = f"{x:+.{digits}g}"
    return text


def fmt_pct(x: float) -> str:
    """A percentage ("+35.1 %", "+3.29e+04 %"), with more decimals where one decimal would
    move it across :data:`MIN_EFFECT_PCT` (0.96 prints "+0.96 %", 0.996 "+0.996 %")."""
    if not math.isfinite(x):
        return "nan %"
    if abs(x) >= 1000:
        return f"{x:+.3g} %"
    decimals = 1
    text = f"{x:+.{decimals}f}"
    while not _same_side(text, x, MIN_EFFECT_PCT) and decimals < 17:
        decimals += 1
        text = f"{x:+.{decimals}f}"
    return text + " %"


# --------------------------------------------------------------------------- failures


@dataclass(frozen=True)
class Failures:
    """The runs of one controller (or one table row) that did not end ``ok``.

    Attributes
    ----------
    runs : int
        All its runs.
    failed : tuple of (str, tuple of int)
        Per status other than ``ok`` (sorted), the seed indices that ended so.
    """

    runs: int
    failed: tuple[tuple[str, tuple[int, ...]], ...]

    @property
    def count(self) -> int:
        """How many runs did not end ok."""
        return sum(len(seeds) for _, seeds in self.failed)

    @property
    def ok(self) -> int:
        """How many runs ended ok (the means are over these)."""
        return self.runs - self.count

    @property
    def rate(self) -> float:
        """The failure rate, ``count / runs`` (NaN without runs)."""
        return self.count / self.runs if self.runs else math.nan

    def rate_text(self) -> str:
        """``"2 of 20 (10 %)"``."""
        return f"{self.count} of {self.runs} ({100.0 * self.rate:.3g} %)"

    def seeds_text(self) -> str:
        """``"diverged at seeds 3, 7; filter_singular at seed 9"`` (empty: none failed)."""
        return "; ".join(f"{status} at seed{'s' if len(seeds) > 1 else ''} "
                         + ", ".join(str(s) for s in seeds) for status, seeds in self.failed)


def failures(statuses: Iterable[str], seeds: Sequence[int] | None = None) -> Failures:
    """The :class:`Failures` of runs with ``statuses`` (run k's seed: ``seeds[k]``, or k)."""
    statuses = [str(s) for s in statuses]
    seeds = list(range(len(statuses))) if seeds is None else [int(s) for s in seeds]
    if len(seeds) != len(statuses):
        raise ValueError(f"failures: {len(statuses)} statuses but {len(seeds)} seeds")
    by: dict[str, list[int]] = {}
    for status, seed in zip(statuses, seeds, strict=True):
        if status != "ok":
            by.setdefault(status, []).append(seed)
    return Failures(len(statuses), tuple((s, tuple(sorted(by[s]))) for s in sorted(by)))
