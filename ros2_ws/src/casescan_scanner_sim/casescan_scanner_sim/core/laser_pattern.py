"""The laser line pattern of the scanner and its sampling into rays (ROS-free).

A laser plane through the scanner origin is a straight line in the normalised image plane
``(u, v) = (x / z / tan(fan/2), y / z / tan(sector/2))`` in ``[-1, 1]^2`` (scanner frame,
optical convention: ``z`` the viewing direction). The default :class:`LaserPattern` is the
MetraSCAN's "7 crosses": two families of 7 parallel lines at +45 deg and -45 deg in
``(u, v)`` (see :mod:`.laser` for why diagonal lines). From frame to frame the families
shift by a fraction ``phase`` of their line spacing, and the samples along the lines are
jittered, so that consecutive frames fill the field.

:func:`line_table` clips the lines of ``K`` frames to the field; :func:`sample_pattern`
places ``n`` stratified samples on the clipped lines of every frame (numpy). The native
kernel samples the same table with the same double-precision operations
(:meth:`.native.NativeScene.pattern`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

#: Golden-ratio conjugate: the default frame-to-frame step of the line phase.
GOLDEN_STEP = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class LaserPattern:
    """Laser line pattern in the normalised image plane of the scanner.

    :param family_angles: direction of each family of parallel lines in the normalised
        image plane ``(u, v)`` (rad, 0 = along ``u`` i.e. the scanner's ``x``, pi/2 =
        along ``v``); default +/- 45 deg (a cross).
    :param lines_per_family: number of parallel lines of each family (default 7).
    """

    family_angles: Tuple[float, ...] = (math.radians(45.0), math.radians(-45.0))
    lines_per_family: int = 7

    @property
    def n_lines(self) -> int:
        """Total number of laser lines (= distinct ``ring`` indices)."""
        return len(self.family_angles) * self.lines_per_family


def line_table(pattern: LaserPattern, phases: np.ndarray) -> Tuple[np.ndarray, ...]:
    """Clip the pattern's lines of ``K`` frames to the field (vectorised over frames).

    :param pattern: the line pattern.
    :param phases: ``(K,)`` line phases (fractions of the line spacing).
    :returns: ``(K, L)`` arrays ``s_lo`` and ``length`` (start and clipped length of each
        line, in the normalised image plane), and ``(K, L)`` arrays ``pu``, ``pv`` (point of
        each line at ``s = 0``) with ``(L,)`` arrays ``eu``, ``ev`` (line directions),
        ``L = pattern.n_lines`` in ``ring`` order.
    """
    fams = np.asarray(pattern.family_angles, dtype=np.float64)
    k_lines = pattern.lines_per_family
    e = np.stack([np.cos(fams), np.sin(fams)], axis=1)          # (F, 2) line direction
    m = np.stack([-e[:, 1], e[:, 0]], axis=1)                    # (F, 2) line normal
    half = np.abs(m).sum(axis=1)                                 # c range of the square
    # each family gets its own phase so that crossings move too
    fam_phase = (phases[:, None] + np.arange(len(fams))[None, :] / len(fams)) % 1.0
    k = np.arange(k_lines)
    c = (-half[None, :, None] + (k[None, None, :] + fam_phase[:, :, None])
         * (2.0 * half[None, :, None] / k_lines))                # (K, F, k_lines)
    # clip each line p = c m + s e to |p_u| <= 1, |p_v| <= 1
    s_lo = np.full(c.shape, -np.inf)
    s_hi = np.full(c.shape, np.inf)
    for ax in range(2):
        ea = e[:, ax][None, :, None]
        pa = c * m[:, ax][None, :, None]
        with np.errstate(divide='ignore', invalid='ignore'):
            a = (-1.0 - pa) / ea
            b = (1.0 - pa) / ea
        inside = np.abs(pa) <= 1.0
        lo = np.where(ea == 0.0, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
        hi = np.where(ea == 0.0, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
        s_lo = np.maximum(s_lo, lo)
        s_hi = np.minimum(s_hi, hi)
    kf = c.shape[0]
    length = np.clip(s_hi - s_lo, 0.0, None).reshape(kf, -1)    # (K, L)
    s_lo = np.where(length > 0.0, s_lo.reshape(kf, -1), 0.0)
    pu = (c * m[:, 0][None, :, None]).reshape(kf, -1)
    pv = (c * m[:, 1][None, :, None]).reshape(kf, -1)
    eu = np.repeat(e[:, 0], k_lines)
    ev = np.repeat(e[:, 1], k_lines)
    return s_lo, length, pu, pv, eu, ev


def sample_pattern(pattern: LaserPattern, tan_u: float, tan_v: float, n: int,
                   jitter: np.ndarray, phases: np.ndarray
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Place ``n`` rays on the lines of each of ``K`` frames (scanner frame).

    The samples are spread uniformly over the total clipped length of the frame's lines
    with a stratified jitter, so every line gets samples in proportion to its length.

    :param pattern: the line pattern.
    :param tan_u: ``tan(fan_angle / 2)``; ``tan_v``: ``tan(sector_angle / 2)``.
    :param n: rays per frame.
    :param jitter: ``(K, n)`` uniform numbers in ``[0, 1)`` (stratified jitter).
    :param phases: ``(K,)`` line phases.
    :returns: ``(R, 3)`` float32 unit directions (scanner frame), ``(R,)`` uint16 line
        index and ``(K,)`` ray counts, ``R = sum(counts)``; a frame whose lines all miss
        the field gets no rays, every other frame ``n``.
    """
    s_lo, length, pu, pv, eu, ev = line_table(pattern, phases)
    kf, n_lines = length.shape
    total = length.sum(axis=1)                                   # (K,)
    ok = total > 0.0
    counts = np.where(ok, n, 0)
    if not np.all(ok):
        s_lo, length, pu, pv, jitter, total = (x[ok] for x in
                                               (s_lo, length, pu, pv, jitter, total))
    kk = s_lo.shape[0]
    directions = np.empty((kk * n, 3), dtype=np.float32)
    if kk == 0 or n == 0:
        return directions, np.zeros(0, dtype=np.uint16), counts
    # stratified samples along the concatenated lines of every frame; normalising each
    # frame's length to 1 and adding the frame index makes one sorted key array
    step = total / n                                             # (K,)
    key = np.arange(n, dtype=np.float64)[None, :] + jitter       # (K, n), in [0, n)
    cum = np.cumsum(length, axis=1)                              # (K, L)
    frame0 = np.arange(kk)[:, None] * float(n)
    ends = np.searchsorted((key + frame0).ravel(),
                           (cum / step[:, None] + frame0).ravel(), side='right')
    pos = key * step[:, None]                                    # arc position
    ends = np.minimum(ends, np.repeat(np.arange(1, kk + 1) * n, n_lines))
    ends[n_lines - 1::n_lines] = np.arange(1, kk + 1) * n        # every ray on a line
    line_counts = np.diff(ends, prepend=0)                       # (K * L,)
    flat_line = np.repeat(np.tile(np.arange(n_lines), kk), line_counts)
    s = pos.ravel() + np.repeat((s_lo - (cum - length)).ravel(), line_counts)
    u = np.repeat(pu.ravel(), line_counts) + s * eu[flat_line]
    v = np.repeat(pv.ravel(), line_counts) + s * ev[flat_line]
    np.clip(u, -1.0, 1.0, out=u)
    np.clip(v, -1.0, 1.0, out=v)
    u *= tan_u
    v *= tan_v
    inv = u * u
    inv += v * v
    inv += 1.0
    np.sqrt(inv, out=inv)
    np.divide(1.0, inv, out=inv)
    np.multiply(u, inv, out=directions[:, 0], casting='same_kind')
    np.multiply(v, inv, out=directions[:, 1], casting='same_kind')
    directions[:, 2] = inv
    return directions, flat_line.astype(np.uint16), counts
