"""Is the world view's board lying on the table? The level check of ``cchp collect calibrate``.

The world frame is the board in the chosen view pair, so nothing inside that
view says whether the board lay level; the other views of the session do.
Every view of camera 0 with a board pose gives the board's plane: its normal
``n`` (world z of that board, camera-0 frame) and centre ``c`` (metres). Two
views are **coplanar** when their normals differ by at most
``COPLANAR_DEG`` and each centre lies within ``COPLANAR_M`` of the other's
plane; a set of coplanar views counts its **placements**, views whose centres
are at least ``PLACEMENT_M`` apart (a board held still in a video gives many
coplanar views but one placement). Boards lying on one table are coplanar at
several placements; boards held in the hand practically never are.

The rule, in order:

1. ``level``: the world view is coplanar with other views at two or more
   placements (the board lay on the table in them too): tilt 0.
2. ``table``: otherwise the largest coplanar set of other views with two or
   more placements is taken as the table; the world view's **tilt** is the
   angle between its normal and the table's. More than ``max_tilt_deg``:
   refused (``tilted``).
3. ``facing``: without such a set, the world view's **facing** angle, between
   its board plane and the plane perpendicular to the cameras' mean optical
   axis, is measured: a board held up to the cameras faces them, one lying on
   the table is seen obliquely. Under ``min_facing_deg``: refused (``faces``).
   Otherwise ``unconfirmed``: accepted, with a note that no other view lies on
   the table.

``accept`` turns a refusal into a warning (recorded in the metrics).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any
from dataclasses import dataclass

import numpy as np

COPLANAR_DEG = 4.0
COPLANAR_M = 0.008
PLACEMENT_M = 0.03


@dataclass(frozen=True)
class BoardPlane:
    """One view's board in the camera-0 frame: unit ``normal`` (3,) (world z of that board), ``centre`` (3,) m."""

    normal: np.ndarray
    centre: np.ndarray


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1))))


def coplanar(a: BoardPlane, b: BoardPlane) -> bool:
    """Same plane: normals within COPLANAR_DEG, each centre within COPLANAR_M of the other's plane."""
    d = b.centre - a.centre
    return (_angle_deg(a.normal, b.normal) <= COPLANAR_DEG and abs(a.normal @ d) <= COPLANAR_M
            and abs(b.normal @ d) <= COPLANAR_M)


def placements(planes: Sequence[BoardPlane]) -> int:
    """Distinct board positions among ``planes`` (greedy: centres at least PLACEMENT_M apart)."""
    kept: list[np.ndarray] = []
    for p in planes:
        if all(np.linalg.norm(p.centre - c) >= PLACEMENT_M for c in kept):
            kept.append(p.centre)
    return len(kept)


def _table(planes: dict[int, BoardPlane], world: int) -> list[int]:
    """The largest set (by placements, >= 2) of mutually coplanar views other than ``world``; [] if none."""
    best: list[int] = []
    for i, p in planes.items():
        if i == world:
            continue
        group = [j for j, q in planes.items() if j != world and (j == i or coplanar(p, q))]
        group = [j for j in group if all(coplanar(planes[j], planes[k]) for k in group)]
        if placements([planes[j] for j in group]) >= 2 and len(group) > len(best):
            best = group
    return best


def check_world_view(planes: dict[int, BoardPlane], world: int, view_axes: Sequence[np.ndarray],
                     max_tilt_deg: float, min_facing_deg: float) -> dict:
    """The level check (module docstring) of view ``world`` among ``planes`` (view index -> plane);
    ``view_axes`` the cameras' optical axes in the camera-0 frame. Returns a JSON-able dict with
    ``verdict`` (level | table | unconfirmed | tilted | faces), ``ok``, ``tilt_deg``, ``facing_deg``
    and the supporting view indexes ``table_views``."""
    w = planes[world]
    axis = np.mean([a / np.linalg.norm(a) for a in view_axes], axis=0)
    theta = _angle_deg(w.normal, -axis)
    facing = min(theta, 180.0 - theta)  # angle between the board plane and the plane perpendicular to the axis
    out: dict[str, Any] = {"facing_deg": facing, "tilt_deg": None, "table_views": [], "max_tilt_deg": max_tilt_deg,
           "min_facing_deg": min_facing_deg}
    same = [i for i, p in planes.items() if i != world and coplanar(w, p)]
    if placements([w] + [planes[i] for i in same]) >= 2:
        return {**out, "verdict": "level", "ok": True, "tilt_deg": 0.0, "table_views": same}
    table = _table(planes, world)
    if table:
        n = np.mean([planes[i].normal for i in table], axis=0)
        tilt = _angle_deg(w.normal, n)
        return {**out, "verdict": "table" if tilt <= max_tilt_deg else "tilted", "ok": tilt <= max_tilt_deg,
                "tilt_deg": tilt, "table_views": table}
    ok = facing >= min_facing_deg
    return {**out, "verdict": "unconfirmed" if ok else "faces", "ok": ok}
