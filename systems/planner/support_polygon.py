"""The support polygon in the horizontal plane, with the feet as rectangles.

Frame W: x forward, y left (m). A foot is placed by its ankle f = (f_x, f_y), as the
sagittal planner places it; its sole is the axis-aligned rectangle (no yaw)

    R(f) = f + R0,    R0 = [heel, toe] x [-w/2, w/2],

heel = `BodyParameters.heel_from_ankle_m`, toe = `toe_from_ankle_m`, w =
`foot_width_m` (the ankle is on the sole's centre line). Every set here is a list of
rows {z : A z <= b}.

- Single support: z in R(f), four rows A0 (z - f) <= b0, linear in (z, f): the
  sagittal rows (18) and their lateral twins.
- Double support, both feet known: the exact support is the convex hull of
  R(f_a) u R(f_b) (`exact_double_support`), for checking a plan after the fact.
  It equals R(f_b) + [0, 1] (f_a - f_b), a Minkowski sum whose area is
  L w + |d_x| w + |d_y| L (d = f_a - f_b, L = toe - heel).
- Double support, a foot's position a decision variable: the hull's edges turn
  with f_a - f_b, so it is bilinear. The planner uses the load-share rectangle
  (`load_share_rows`): at a node where foot a carries the share w in [0, 1] of the
  weight, fixed by the schedule, each foot has its own CoP p_a in R(f_a), p_b in
  R(f_b), and z = w p_a + (1 - w) p_b. For a fixed w that set is the foot-sized
  rectangle R(w f_a + (1 - w) f_b) (both soles are the same R0, and w R0 + (1 - w) R0
  = R0), four rows linear in (z, f_a, f_b) and no extra variables. It is inside the
  exact hull: if q = z - w f_a - (1 - w) f_b is in R0, then p_a = f_a + q and
  p_b = f_b + q are on the soles and z = w p_a + (1 - w) p_b is a convex combination
  of them. It reduces to single support at w = 1 and w = 0, and as w sweeps from 1 to
  0 across the double support the rectangle sweeps the whole hull; at one instant it
  covers L w / (L w + |d_x| w + |d_y| L) of it (`load_share_coverage`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

from balance_mpc.models.errors import ParameterError, finite_number, require
from balance_mpc.models.parameters import BodyParameters

_A0 = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


@dataclass(frozen=True)
class Sole:
    """The sole R0 relative to its ankle (m).

    Attributes:
        heel_m: heel x minus ankle x (m), <= 0.
        toe_m: toe x minus ankle x (m), > heel_m.
        width_m: sole width (m), > 0; the sole spans [-width/2, width/2] in y.
    """

    heel_m: float
    toe_m: float
    width_m: float

    def __post_init__(self):
        require(finite_number(self.heel_m) and self.heel_m <= 0, "Sole.heel_m",
                self.heel_m, "a finite number <= 0")
        require(finite_number(self.toe_m) and self.toe_m > self.heel_m, "Sole.toe_m",
                self.toe_m, f"a finite number > heel_m = {self.heel_m}")
        require(finite_number(self.width_m) and self.width_m > 0, "Sole.width_m",
                self.width_m, "a finite number > 0")

    @staticmethod
    def of(body: BodyParameters) -> "Sole":
        """The sole of `body`: its foot length about the ankle, its foot width."""
        return Sole(body.heel_from_ankle_m, body.toe_from_ankle_m, body.foot_width_m)

    @property
    def length_m(self) -> float:
        """Sole length toe - heel (m)."""
        return self.toe_m - self.heel_m

    @property
    def b0(self) -> np.ndarray:
        """(4,) right-hand sides of A0 q <= b0, q in R0 (A0: +x, -x, +y, -y)."""
        h = self.width_m / 2
        return np.array([self.toe_m, -self.heel_m, h, h])

    def corners(self, f) -> np.ndarray:
        """(4, 2) corners of R(f), counter-clockwise from the heel's right corner (m)."""
        fx, fy = _point(f, "f")
        h = self.width_m / 2
        return np.array([[fx + self.heel_m, fy - h], [fx + self.toe_m, fy - h],
                         [fx + self.toe_m, fy + h], [fx + self.heel_m, fy + h]])


def _point(p, name: str) -> Tuple[float, float]:
    a = np.asarray(p, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} = {p!r} is not allowed: {name} must be two finite "
                             f"numbers (x, y) in m.")
    return float(a[0]), float(a[1])


def single_support_rows(sole: Sole, f) -> Tuple[np.ndarray, np.ndarray]:
    """Rows (A (4, 2), b (4,)) of z in R(f): A z <= b.

    As rows on the foot, A z - A f <= b0 (`Sole.b0`): linear in (z, f).
    """
    fx, fy = _point(f, "f")
    return _A0.copy(), sole.b0 + _A0 @ np.array([fx, fy])


def load_share_rows(sole: Sole, w: float):
    """The conservative double support of a node where foot a carries the share w.

    z in R(w f_a + (1 - w) f_b) (the module's docstring: inside the exact hull),
    as four rows A_z z + A_a f_a + A_b f_b <= b, linear in z and both feet.

    Args:
        sole: the feet's sole.
        w: the share of the weight on foot a, in [0, 1] (1: single support on a).

    Returns:
        A_z (4, 2), A_a (4, 2), A_b (4, 2), b (4,).
    """
    require(finite_number(w) and 0.0 <= w <= 1.0, "w", w, "a number in [0, 1]")
    return _A0.copy(), -w * _A0, -(1.0 - w) * _A0, sole.b0


def linear_load_share(t_s: np.ndarray, start_s: float, duration_s: float) -> np.ndarray:
    """The share w(t) of the foot being unloaded, from 1 at `start_s` to 0 at
    `start_s + duration_s`, clipped to [0, 1] outside (the schedule's choice of w)."""
    require(finite_number(duration_s) and duration_s > 0, "duration_s", duration_s,
            "a finite number > 0")
    return np.clip(1.0 - (np.asarray(t_s, float) - start_s) / duration_s, 0.0, 1.0)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull of 2-D points, counter-clockwise (Andrew's
    monotone chain; collinear points dropped)."""
    p = np.unique(np.asarray(points, float), axis=0)  # sorted by x, then y
    if len(p) < 3:
        return p

    def half(seq):
        out = []
        for q in seq:
            while len(out) >= 2 and _cross(out[-2], out[-1], q) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]
    return np.array(half(p) + half(p[::-1]))


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def polygon_rows(vertices: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Rows (A (k, 2), b (k,)) with unit normals of a convex polygon given by its
    counter-clockwise vertices."""
    v = np.asarray(vertices, float)
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, v)


def exact_double_support(sole: Sole, f_a, f_b) -> Tuple[np.ndarray, np.ndarray]:
    """Rows (A, b) of the convex hull of R(f_a) u R(f_b), both feet known (exact)."""
    return polygon_rows(convex_hull(np.vstack([sole.corners(f_a), sole.corners(f_b)])))


def polygon_area(vertices: np.ndarray) -> float:
    """Area of a polygon from its counter-clockwise vertices (shoelace) (m^2)."""
    x, y = np.asarray(vertices, float).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def load_share_coverage(sole: Sole, f_a, f_b) -> float:
    """The fraction of the exact double-support hull that the load-share rectangle
    covers at one instant: L w / (L w + |d_x| w + |d_y| L), d = f_a - f_b."""
    (ax, ay), (bx, by) = _point(f_a, "f_a"), _point(f_b, "f_b")
    L, w = sole.length_m, sole.width_m
    return L * w / (L * w + abs(ax - bx) * w + abs(ay - by) * L)


def contains(A: np.ndarray, b: np.ndarray, z: np.ndarray, tol: float = 1e-12):
    """Whether each point of z ((2,) or (k, 2)) satisfies A z <= b + tol."""
    z = np.asarray(z, float)
    return np.all(z @ np.asarray(A).T <= np.asarray(b) + tol, axis=-1)
