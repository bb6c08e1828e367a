"""Analytic ego motion for synthetic scenes: a path of straight and circular pieces, a piecewise-linear speed.

Everything is closed-form, so a test can compare converted values with exact truth: the arc length s(t) is the
integral of a piecewise-linear speed (piecewise quadratic), and the pose at s follows from piecewise-constant
curvature.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

SCENE_KINDS = ("straight", "left_turn", "right_turn", "stop_and_go", "accelerate")


@dataclass(frozen=True)
class Piece:
    """A path piece: ``length_m`` of constant ``curvature`` (1/m, positive turns left)."""

    length_m: float
    curvature: float


@dataclass(frozen=True)
class Motion:
    """Ego motion: a start pose, path pieces, and speed knots (time s, speed m/s), linear between knots."""

    origin_xy: tuple[float, float]
    heading_rad: float
    pieces: tuple[Piece, ...]
    knots_t: tuple[float, ...]
    knots_v: tuple[float, ...]

    def arc_length(self, t: F64) -> F64:
        """s(t), exact integral of the piecewise-linear speed; t in seconds from the scene start."""
        kt, kv = np.asarray(self.knots_t), np.asarray(self.knots_v)
        t_raw = np.asarray(t, dtype=np.float64)
        t = np.clip(t_raw, kt[0], None)
        seg_s = np.concatenate([[0.0], np.cumsum(0.5 * (kv[1:] + kv[:-1]) * np.diff(kt))])
        i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 1)
        last = i >= len(kt) - 1
        i_safe = np.minimum(i, len(kt) - 2)
        dt = t - kt[i_safe]
        a = (kv[i_safe + 1] - kv[i_safe]) / (kt[i_safe + 1] - kt[i_safe])
        s = seg_s[i_safe] + kv[i_safe] * dt + 0.5 * a * dt * dt
        s_last = seg_s[-1] + kv[-1] * (t - kt[-1])
        before = kv[0] * (t_raw - kt[0])  # before the first knot: constant speed backwards
        return np.asarray(np.where(t_raw < kt[0], before, np.where(last, s_last, s)))

    def speed(self, t: F64) -> F64:
        """Speed at times ``t`` (s), m/s: piecewise linear between the knots."""
        return np.asarray(np.interp(t, self.knots_t, self.knots_v))

    def speed_rate(self, t: F64) -> F64:
        """d speed / dt, exact: the slope of the knot segment (right-sided at a knot; 0 outside the knots)."""
        kt, kv = np.asarray(self.knots_t), np.asarray(self.knots_v)
        t = np.asarray(t, dtype=np.float64)
        i = np.searchsorted(kt, t, side="right") - 1
        j = np.clip(i, 0, len(kt) - 2)
        return np.asarray(np.where((i >= 0) & (i < len(kt) - 1), (kv[j + 1] - kv[j]) / (kt[j + 1] - kt[j]), 0.0))

    def pose_at_s(self, s: F64) -> tuple[F64, F64]:
        """((..., 2) xy, (...,) heading) at arc lengths s (the last piece extends straight past the end)."""
        s = np.asarray(s, dtype=np.float64)
        x0, y0 = self.origin_xy
        h0 = self.heading_rad
        starts_xy: list[tuple[float, float]] = []
        starts_h: list[float] = []
        starts_s: list[float] = []
        x, y, h, acc = x0, y0, h0, 0.0
        for p in self.pieces:
            starts_xy.append((x, y))
            starts_h.append(h)
            starts_s.append(acc)
            (xa, ya), ha = _advance(x, y, h, p.curvature, p.length_m)
            x, y, h = float(xa), float(ya), float(ha)
            acc += p.length_m
        pieces = [*self.pieces, Piece(np.inf, 0.0)]
        starts_xy.append((x, y))
        starts_h.append(h)
        starts_s.append(acc)
        k = np.clip(np.searchsorted(np.asarray(starts_s), s, side="right") - 1, 0, len(pieces) - 1)
        out_xy = np.zeros((*s.shape, 2))
        out_h = np.zeros(s.shape)
        for j, p in enumerate(pieces):
            m = k == j
            if not m.any():
                continue
            ds = s[m] - starts_s[j]
            xy, hh = _advance(starts_xy[j][0], starts_xy[j][1], starts_h[j], p.curvature, ds)
            out_xy[m] = np.stack(xy, axis=-1) if isinstance(xy, tuple) else xy
            out_h[m] = hh
        return out_xy, out_h

    def curvature_at_s(self, s: F64) -> F64:
        """Path curvature (1/m) at arc lengths s (0 on the straight extensions)."""
        s = np.asarray(s, dtype=np.float64)
        out = np.zeros(s.shape)
        acc = 0.0
        for p in self.pieces:
            out[(s >= acc) & (s < acc + p.length_m)] = p.curvature
            acc += p.length_m
        return out

    def pose(self, t: F64) -> tuple[F64, F64]:
        """Position (..., 2) in metres and heading (...,) in radians at times ``t`` (s), global frame."""
        return self.pose_at_s(self.arc_length(t))

    @property
    def path_length_m(self) -> float:
        """Total length of the path, metres."""
        return float(sum(p.length_m for p in self.pieces))


def _advance(x: float, y: float, h: float, kappa: float, ds: F64 | float) -> tuple[tuple[F64, F64], F64]:
    ds = np.asarray(ds, dtype=np.float64)
    if abs(kappa) < 1e-12:
        return (x + ds * np.cos(h), y + ds * np.sin(h)), h + 0.0 * ds
    h1 = h + kappa * ds
    return (x + (np.sin(h1) - np.sin(h)) / kappa, y - (np.cos(h1) - np.cos(h)) / kappa), h1


def make_motion(kind: str, duration_s: float, origin_xy: tuple[float, float], heading_rad: float) -> Motion:
    """The five scene kinds the generator covers."""
    T = duration_s + 2.0
    knots_t: tuple[float, ...]
    knots_v: tuple[float, ...]
    pieces: tuple[Piece, ...]
    if kind == "straight":
        knots_t, knots_v = (0.0, T), (8.0, 8.0)
        pieces = (Piece(8.0 * T + 50, 0.0),)
    elif kind in ("left_turn", "right_turn"):
        v = 6.0
        knots_t, knots_v = (0.0, T), (v, v)
        radius = 15.0
        turn = Piece(radius * np.pi / 2, (1 if kind == "left_turn" else -1) / radius)
        lead = max(v * T * 0.3, 5.0)
        pieces = (Piece(lead, 0.0), turn, Piece(v * T + 50, 0.0))
    elif kind == "stop_and_go":
        # Moving, braking to a stop, a zero-speed stretch, then pulling away again.
        knots_t, knots_v = (0.0, 4.0, 6.5, 11.0, 14.0, max(T, 15.0)), (5.0, 5.0, 0.0, 0.0, 5.0, 5.0)
        pieces = (Piece(5.0 * T + 50, 0.0),)
    elif kind == "accelerate":
        knots_t, knots_v = (0.0, 8.0, max(T, 9.0)), (1.0, 13.0, 13.0)
        pieces = (Piece(13.0 * T + 50, 0.0),)
    else:
        raise ValueError(f"unknown scene kind {kind!r}; choose from {SCENE_KINDS}")
    return Motion(origin_xy, heading_rad, pieces, knots_t, knots_v)
