"""The duration search as generators: one optimal cost at a time, so that it can pause.

The planner's duration search (`planner.durations.DurationSearcher`) over (D1, D2): a
coarse scan, then Brent's method on each duration in turn. Written as a generator it
yields each point it needs, (d1, d2), and is sent that point's value: a caller drives
it to the end at once (no budget: the converged search) or a few points a tick (a
budget of QP solves per tick; it converges over ticks on a state that holds still).
`DurationSearch` is such a search as plain data (how it was made, the values it has
been sent), which the gait state carries from tick to tick; `DurationSearch.remake`
turns it back into a live `ResumableSearch`.

`bounded_brent` is scipy's `minimize_scalar(method="bounded")` (Brent's method on an
interval: golden sections and parabolic steps), operation for operation, so that the
points it asks for and its answer are scipy's to the last bit (tested).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import sqrt
from typing import Generator, List, Optional, Tuple

import numpy as np

Point = Tuple[float, float]

WARM_BRACKET_S = 0.04  # half-width of a warm search's bracket around its origin (s)


def _sign(x: float) -> float:
    """numpy's sign of a float, as a float."""
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0 * x)


# bounded_brent follows SciPy's _minimize_scalar_bounded statement for statement.
# SciPy's license, which covers that code:
#
#   Copyright (c) 2001-2002 Enthought, Inc. 2003, SciPy Developers.
#   All rights reserved.
#
#   Redistribution and use in source and binary forms, with or without
#   modification, are permitted provided that the following conditions
#   are met:
#
#   1. Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#   2. Redistributions in binary form must reproduce the above
#      copyright notice, this list of conditions and the following
#      disclaimer in the documentation and/or other materials provided
#      with the distribution.
#
#   3. Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived
#      from this software without specific prior written permission.
#
#   THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS
#   "AS IS" AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT
#   LIMITED TO, THE IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR
#   A PARTICULAR PURPOSE ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT
#   OWNER OR CONTRIBUTORS BE LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL,
#   SPECIAL, EXEMPLARY, OR CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT
#   LIMITED TO, PROCUREMENT OF SUBSTITUTE GOODS OR SERVICES; LOSS OF USE,
#   DATA, OR PROFITS; OR BUSINESS INTERRUPTION) HOWEVER CAUSED AND ON ANY
#   THEORY OF LIABILITY, WHETHER IN CONTRACT, STRICT LIABILITY, OR TORT
#   (INCLUDING NEGLIGENCE OR OTHERWISE) ARISING IN ANY WAY OUT OF THE USE
#   OF THIS SOFTWARE, EVEN IF ADVISED OF THE POSSIBILITY OF SUCH DAMAGE.
def bounded_brent(lo: float, hi: float, xatol: float, maxiter: int = 500
                  ) -> Generator[float, float, Tuple[float, float, int]]:
    """Minimises f on [lo, hi]: yields each x to evaluate and is sent f(x).

    Returns (x, f(x), evaluations) of the best point, as scipy's result's x, fun, nfev.
    """
    # Plain floats where scipy has numpy scalars: the same IEEE operations (so the
    # same points to the last bit), without numpy's per-call cost, which matters
    # when a search is replayed (`ResumableSearch.replay`).
    sqrt_eps = sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - sqrt(5.0))
    a, b = lo, hi
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = yield x
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = 1
        if abs(e) > tol1:  # a parabolic fit
            golden = 0
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r = e
            e = rat
            if (abs(p) < abs(0.5 * q * r)) and (p > q * (a - xf)) and \
                    (p < q * (b - xf)):
                rat = (p + 0.0) / q
                x = xf + rat
                if ((x - a) < tol2) or ((b - x) < tol2):
                    si = _sign(xm - xf) + ((xm - xf) == 0)
                    rat = tol1 * si
            else:
                golden = 1
        if golden:  # a golden-section step
            e = (a - xf) if xf >= xm else (b - xf)
            rat = golden_mean * e
        si = _sign(rat) + (rat == 0)
        x = xf + si * max(abs(rat), tol1)
        fu = yield x
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if (fu <= fnfc) or (nfc == xf):
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif (fu <= ffulc) or (fulc == xf) or (fulc == nfc):
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxiter:
            break
    return xf, fx, num


def cold_search(b1: Tuple[float, float], b2: Tuple[float, float], tol: float,
                keep_stepping: bool) -> Generator[Point, float, Point]:
    """The duration search from a cold scan, as a generator:
    yields each (d1, d2) whose value it needs and is sent it (repeats included: the
    caller caches); returns the best (d1, d2).

    Two lines of a coarse grid (equal durations; every later step as long as allowed),
    the best point of each a start; from each start Brent's method on D1, D2 and D1
    again in a bracket of one grid spacing, widened to the whole range when the optimum
    lands on the bracket's edge; the better result wins.
    """
    lines, spacing = cold_scan(b1, b2, keep_stepping)
    starts = []
    for line in lines:
        values = []
        for p in line:
            values.append((yield p))
        starts.append(line[int(np.argmin(values))])  # min(): the first of equal values
    sweeps = (0, 1, 0) if keep_stepping else (0,)
    return (yield from bracketed_sweeps(starts, b1, b2, tol, spacing, sweeps))


def cold_scan(b1: Tuple[float, float], b2: Tuple[float, float],
              keep_stepping: bool) -> Tuple[List[List[Point]], float]:
    """The cold search's coarse grid: (its lines of (d1, d2) points, the grid's
    spacing). Eight later durations evenly over b2; the first line has D1 = D2 (D1
    clipped to b1), the second (when stepping goes on) every later step as long as
    allowed."""
    (lo1, hi1), (lo2, hi2) = b1, b2
    grid = np.linspace(lo2, hi2, 8)
    lines: List[List[Point]] = [[(float(np.clip(g, lo1, hi1)), float(g)) for g in grid]]
    if keep_stepping:
        lines.append([(float(np.clip(g, lo1, hi1)), float(hi2)) for g in grid])
    return lines, float(grid[1] - grid[0])


def bracketed_sweeps(starts: List[Point], b1: Tuple[float, float],
                     b2: Tuple[float, float], tol: float, half: float,
                     sweeps: Tuple[int, ...]) -> Generator[Point, float, Point]:
    """From each start, Brent's method on the durations in `sweeps` in turn (0: D1,
    1: D2), each in a bracket of +-half around the current value, widened to the whole
    range when its optimum lands on the bracket's edge; returns the best end point."""
    (lo1, hi1), (lo2, hi2) = b1, b2
    results = []
    for d1, d2 in dict.fromkeys(starts):
        for coordinate in sweeps:
            lo, hi = (lo1, hi1) if coordinate == 0 else (lo2, hi2)
            current = d1 if coordinate == 0 else d2

            def point(x, d1=d1, d2=d2, coordinate=coordinate) -> Point:
                return (x, d2) if coordinate == 0 else (d1, x)

            for width in (half, None):
                a_, b_ = (lo, hi) if width is None else (max(lo, current - width),
                                                       min(hi, current + width))
                if b_ - a_ < tol:
                    break
                brent = bounded_brent(a_, b_, tol)
                x = next(brent)
                try:
                    while True:
                        x = brent.send((yield point(float(x))))
                except StopIteration as done:
                    x_best = done.value[0]
                # Brent can miss an optimum on a bound: compare with the start.
                f_best = yield point(float(x_best))
                f_current = yield point(current)
                x = float(min([(f_best, x_best), (f_current, current)])[1])
                on_edge = (x - a_ < 2 * tol and a_ > lo) or (b_ - x < 2 * tol and b_ < hi)
                current = x
                if not on_edge:
                    break
            if coordinate == 0:
                d1 = current
            else:
                d2 = current
        results.append(((yield (d1, d2)), d1, d2))
    _, d1, d2 = min(results)
    return d1, d2


def warm_search(origin: Point, b1: Tuple[float, float], b2: Tuple[float, float],
                tol: float, keep_stepping: bool) -> Generator[Point, float, Point]:
    """The duration search around a known point, as a generator (see `cold_search`).

    From the origin, Brent's method on D1 then D2 in a bracket of +-WARM_BRACKET_S,
    each widened to the whole range when its optimum lands on the bracket's edge. When
    stepping goes on, the same from a second start, the point of the cold scan's other
    line through the origin's D1 (equal durations, D2 = D1, or every later step as
    long as allowed, D2 at its upper bound: whichever is farther from the origin's
    D2), and the better end wins. The cost has a basin in D2 along each line, and D1's
    optimum differs between them (the double support after each touch-down shifts
    the later touch-downs against the time grid): a search from one start alone stays
    in the basin it starts in.
    """
    starts = [origin]
    if keep_stepping:
        (lo2, hi2) = b2
        lines = (float(np.clip(origin[0], lo2, hi2)), float(hi2))
        other = max(lines, key=lambda d2: abs(d2 - origin[1]))
        if abs(other - origin[1]) > tol:
            starts.append((origin[0], other))
    return (yield from bracketed_sweeps(starts, b1, b2, tol, WARM_BRACKET_S,
                                        (0, 1) if keep_stepping else (0,)))


class ResumableSearch:
    """A search generator driven a few points at a time (a real-time iteration).

    Each `advance` sends the pending point's value and the next ones', up to `n`
    points, computed by that call's `value` (the tick's state): on a state that holds
    still the search ends, after as many points as the converged search takes, at the
    converged search's answer. `feed` sends one value the caller computed itself.

    The values sent so far are kept (`values`): a generator is deterministic in what
    it is sent, so `replay` remakes one in the same state from a new generator and
    those values. A search can so be carried as plain data (how it was made and the
    values, e.g. in a Drake context, which copies its state and cannot copy a
    generator) and resumed from it.
    """

    def __init__(self, search: Generator[Point, float, Point]):
        self._search = search
        self._pending = next(search)
        self.answer = None
        self.values: List[float] = []

    @classmethod
    def replay(cls, search: Generator[Point, float, Point], values) -> "ResumableSearch":
        """A new search generator sent `values` in turn: the state of the search that
        was sent them."""
        resumed = cls(search)
        for v in values:
            if resumed.done:
                raise ValueError("ResumableSearch.replay: more values than the search "
                                 "asks for (not the generator they were sent to)")
            resumed.feed(v)
        return resumed

    @property
    def done(self) -> bool:
        return self.answer is not None

    @property
    def points(self) -> int:
        """How many values the search has been sent."""
        return len(self.values)

    @property
    def pending(self) -> Point:
        """The point whose value the search waits for (while not done)."""
        return self._pending

    def feed(self, v: float) -> None:
        """Sends the pending point's value."""
        if self.done:
            raise ValueError("ResumableSearch.feed: the search has ended")
        self.values.append(float(v))
        try:
            self._pending = self._search.send(v)
        except StopIteration as finished:
            self.answer = finished.value

    def advance(self, value, n: int) -> None:
        """Evaluates up to n of the points the search asks for, with value(d1, d2)."""
        for _ in range(n):
            if self.done:
                return
            self.feed(value(*self._pending))


@dataclass(frozen=True)
class DurationSearch:
    """A duration search, carried from tick to tick as data.

    The search is one of this module's generators: a cold search (`cold`: the coarse
    scan and the bracketed Brent sweeps, `cold_search`) or a warm one (bracketed Brent
    sweeps from the best of `origin_s` and the cold scan's lines through it,
    `warm_search`), made in terms of the first step's
    total duration from its lift-off, so that its points stay put while the step runs.
    What it has been sent so far (`values`) remakes it on any tick (`remake`); a
    planner keeps the live generator as a cache only.

    Attributes:
        keep_stepping: which schedule's durations are searched: stepping on after the
            first step (D1 and D2), or stopping after it (D1 only).
        center_s: the best (D1 total, D2) (s) known: the first point evaluated next
            tick, and the plan's durations when nothing better turns up.
        bounds_s: ((lo1, hi1), (lo2, hi2)) (s), D1 total, when the search was made.
        cold: a cold search (else warm, around origin_s).
        origin_s: a warm search's start (D1 total, D2) (s).
        values: the values the search has been sent, in order.
        direction: side of a last step (see build_schedule).
        other_s: the other schedule's (D1 total, D2) (s), where a tick in a swing
            evaluates it: the searched schedule's centre when the search switched to
            this one (None: at this one's centre).
    """

    keep_stepping: bool
    center_s: Tuple[float, float]
    bounds_s: Tuple[Tuple[float, float], Tuple[float, float]]
    cold: bool = False
    origin_s: Tuple[float, float] = (0.0, 0.0)
    values: Tuple[float, ...] = ()
    direction: int = 1
    other_s: Optional[Tuple[float, float]] = None

    def remake(self, tol: float) -> ResumableSearch:
        """The live search this data describes: a new generator (tolerance `tol`, s)
        replayed with `values`, in the state of the one they were sent to."""
        b1, b2 = self.bounds_s
        if self.cold:
            gen = cold_search(b1, b2, tol, self.keep_stepping)
        else:
            gen = warm_search(self.origin_s, b1, b2, tol, self.keep_stepping)
        return ResumableSearch.replay(gen, self.values)
