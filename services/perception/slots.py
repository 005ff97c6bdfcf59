"""Slot assignment and shelf state.

A detection's position is the estimated book *center* (the front face seen in depth, moved half a
book depth into the shelf, see `pipeline`), so it is compared in 3D with the center of a book
standing in each slot: `shelf.slot_floor(k)` raised by half the book's height. Nearest center within
`tolerance` wins; anything else is reported as an anomaly, never guessed away.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from schemas.arm import CameraIntrinsics
from schemas.common import Token
from schemas.config import CellConfig, ShelfConfig
from schemas.perception import Anomaly, BookOffset, Detection, PerceivedBook, ShelfState
from schemas.settings import PerceptionSettings, default
from services.perception.drift import SHIFT_THRESHOLD_M, mount_check, unreadable
from services.perception.geometry import back_project, project
from sonrt.transforms import transform_points

DEFAULT_TOLERANCE = default(PerceptionSettings, "slot_tolerance_m")  # m; a slot pitch is 0.15 m, a book 0.035 m thick
OFFSET_RADIUS = 0.12  # m: books further from every slot are not measured against one (off the shelf)


def slot_center(cell: CellConfig, slot: int, cls: str) -> np.ndarray:
    """Where the center of a book of class `cls` is when it stands upright in `slot` (as an array)."""
    return np.array(cell.book_center(slot, cls))


def slots_of_rows(shelf: ShelfConfig, rows: list[int]) -> list[int]:
    return [k for k in range(shelf.num_slots) if shelf.slot_row_col(k)[0] in rows]


def inside_shelf(shelf: ShelfConfig, p: np.ndarray) -> bool:
    y_half = shelf.width / 2
    z_low, z_high = min(shelf.row_board_z), max(shelf.row_board_z) + shelf.inner_height
    return (
        shelf.front_x - 0.05 <= p[0] <= shelf.front_x + shelf.inner_depth
        and abs(p[1] - shelf.center_y) <= y_half
        and z_low <= p[2] <= z_high
    )


@dataclass
class RowScan:
    """The outcome of one view: tokens of the rows it covers, the anomalies seen there, and where the
    books seen are against their nearest slots (for the mount check)."""

    rows: list[int]
    tokens: dict[int, Token]
    anomalies: list[Anomaly] = field(default_factory=list)
    offsets: list[BookOffset] = field(default_factory=list)
    books: dict[int, PerceivedBook] = field(default_factory=dict)  # slot -> the book it holds (tokens that are a class)


def assign_slots(
    detections: list[Detection],
    cell: CellConfig,
    rows: list[int],
    unknown_occupied: list[int] = (),
    tolerance: float = DEFAULT_TOLERANCE,
) -> RowScan:
    """Tokens and anomalies for `rows` from one frame's detections.

    Detections nearest to a slot of another row are ignored (a view may see part of the next row).
    """
    shelf = cell.shelf
    covered = slots_of_rows(shelf, rows)
    per_slot: dict[int, list[Detection]] = {k: [] for k in covered}
    anomalies: list[Anomaly] = []
    offsets: list[BookOffset] = []
    for det in detections:
        p = np.array(det.position_base)
        if det.pose == "lying":  # not a slot's book: the slot it lies in, for a person to set it upright
            floors = [np.array(shelf.slot_floor(k)) for k in range(shelf.num_slots)]
            gaps = [np.linalg.norm((p - f)[1:] - (0.0, cell.book_size(det.cls)[0] / 2)) for f in floors]
            nearest = int(np.argmin(gaps))
            if nearest in per_slot and gaps[nearest] <= OFFSET_RADIUS:
                anomalies.append(
                    Anomaly(
                        kind="lying",
                        slot=nearest,
                        classes=[det.cls],
                        positions=[det.position_base],
                        detail=f"a {det.cls} book lies on its side in slot {nearest}",
                    )
                )
            continue
        distances = [np.linalg.norm(p - slot_center(cell, k, det.cls)) for k in range(shelf.num_slots)]
        nearest = int(np.argmin(distances))
        if nearest not in per_slot:
            continue
        if distances[nearest] <= OFFSET_RADIUS:
            offset = p - slot_center(cell, nearest, det.cls)
            offsets.append(BookOffset(slot=nearest, cls=det.cls, offset=tuple(float(v) for v in offset)))
        if distances[nearest] <= tolerance:
            per_slot[nearest].append(det)
        elif inside_shelf(shelf, p):
            anomalies.append(
                Anomaly(
                    kind="between_slots",
                    slot=nearest,
                    classes=[det.cls],
                    positions=[det.position_base],
                    detail=f"{det.cls} is {distances[nearest] * 1000:.0f} mm from the center of slot {nearest}",
                )
            )
        else:
            anomalies.append(
                Anomaly(
                    kind="outside_shelf",
                    slot=nearest,
                    classes=[det.cls],
                    positions=[det.position_base],
                    detail=f"{det.cls} at {np.round(p, 3).tolist()} is not inside the shelf",
                )
            )
    tokens: dict[int, Token] = {}
    books: dict[int, PerceivedBook] = {}
    for k, dets in per_slot.items():
        tokens[k] = dets[0].cls if len(dets) == 1 else None
        if len(dets) == 1:
            books[k] = PerceivedBook(
                slot=k, cls=dets[0].cls, center=dets[0].position_base, size=cell.book_size(dets[0].cls)
            )
        if len(dets) > 1:
            anomalies.append(
                Anomaly(
                    kind="two_in_slot",
                    slot=k,
                    classes=[d.cls for d in dets],
                    positions=[d.position_base for d in dets],
                    detail=f"{len(dets)} books ({', '.join(d.cls for d in dets)}) in slot {k}",
                )
            )
    flagged = {a.slot for a in anomalies}
    for k in unknown_occupied:
        if k in per_slot and not per_slot[k] and k not in flagged:
            anomalies.append(
                Anomaly(kind="unknown_occupied", slot=k, detail=f"slot {k} holds something no color class matches")
            )
    return RowScan(rows=list(rows), tokens=tokens, anomalies=anomalies, offsets=offsets, books=books)


def occupied_without_color(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    base_from_camera,
    color_mask: np.ndarray,
    cell: CellConfig,
    slots: list[int],
    min_area: int,
    stride: int = 2,
) -> list[int]:
    """Those of `slots` where depth shows something standing in front of the back wall, outside every color blob.

    Each slot's free volume (above its board, below the next, in front of the back wall) is projected
    into the image; pixels there whose depth puts them inside that volume and that no color mask covers
    are counted. More than `min_area` such pixels means an object of no known color.
    """
    shelf = cell.shelf
    camera_from_base = base_from_camera.inverse()
    height, width = depth.shape
    margin = 0.015  # m, keeps board tops, the back wall and the slot borders out
    occupied = []
    for k in slots:
        _, fy, fz = shelf.slot_floor(k)
        lo = np.array([shelf.front_x, fy - shelf.slot_pitch / 2 + margin, fz + margin])
        hi = np.array(
            [
                shelf.front_x + shelf.inner_depth - margin,
                fy + shelf.slot_pitch / 2 - margin,
                fz + shelf.inner_height - margin,
            ]
        )
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        corners_cam = transform_points(camera_from_base, corners)
        if np.any(corners_cam[:, 2] <= 0.01):
            continue  # the slot is (partly) behind the camera: not in this view
        pixels = project(corners_cam, intrinsics)
        u0, v0 = np.clip(np.floor(pixels.min(axis=0)).astype(int), 0, [width, height])
        u1, v1 = np.clip(np.ceil(pixels.max(axis=0)).astype(int), 0, [width, height])
        if u1 <= u0 or v1 <= v0:
            continue
        vs, us = np.mgrid[v0:v1:stride, u0:u1:stride]
        z = depth[vs, us]
        keep = (z > 0) & (color_mask[vs, us] == 0)
        points = transform_points(base_from_camera, back_project(us[keep], vs[keep], z[keep], intrinsics))
        inside = np.all((points >= lo) & (points <= hi), axis=1)
        if inside.sum() * stride * stride >= min_area:
            occupied.append(k)
    return occupied


@dataclass(frozen=True)
class _Row:
    tokens: list[Token]
    anomalies: list[Anomaly]
    frame_id: int
    offsets: list[BookOffset]
    books: list[PerceivedBook]


class ShelfTracker:
    """The latest scan of each row, combined into one shelf state."""

    def __init__(self, cell: CellConfig, drift_threshold_m: float = SHIFT_THRESHOLD_M):
        self.cell = cell
        self.drift_threshold_m = drift_threshold_m
        self._rows: dict[int, _Row] = {}

    def update(self, scan: RowScan, frame_id: int) -> None:
        shelf = self.cell.shelf
        for row in scan.rows:
            if not 0 <= row < shelf.rows:
                raise ValueError(f"row {row} outside 0..{shelf.rows - 1}")
        for row in scan.rows:
            tokens = [scan.tokens.get(k) for k in slots_of_rows(shelf, [row])]
            anomalies = [a for a in scan.anomalies if shelf.slot_row_col(a.slot)[0] == row]
            offsets = [o for o in scan.offsets if shelf.slot_row_col(o.slot)[0] == row]
            books = [b for k, b in sorted(scan.books.items()) if shelf.slot_row_col(k)[0] == row]
            self._rows[row] = _Row(tokens, anomalies, frame_id, offsets, books)

    def state(self) -> ShelfState:
        shelf = self.cell.shelf
        slots: list[Token] = [None] * shelf.num_slots
        anomalies: list[Anomaly] = []
        for row, scanned in sorted(self._rows.items()):
            for k, token in zip(slots_of_rows(shelf, [row]), scanned.tokens):
                slots[k] = token
            anomalies.extend(scanned.anomalies)
        check = mount_check(
            [o for scanned in self._rows.values() for o in scanned.offsets],
            [row for row, scanned in self._rows.items() if unreadable(scanned.anomalies)],
            shelf.rows,
            self.drift_threshold_m,
        )
        return ShelfState(
            slots=slots,
            anomalies=anomalies,
            rows_scanned=sorted(self._rows),
            frame_ids={row: scanned.frame_id for row, scanned in self._rows.items()},
            ok=not anomalies and len(self._rows) == shelf.rows,
            mount_check=check,
            books=[b for _, scanned in sorted(self._rows.items()) for b in scanned.books],
        )
