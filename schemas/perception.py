"""Perception's wire messages and its color dictionary config.

Positions are in the robot base frame, meters. Pixels are (u, v): u to the right, v down.
Hue follows OpenCV's 8-bit HSV convention: H in 0..179 (degrees / 2), S and V in 0..255.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field, model_validator

from schemas.common import FiniteVec3, Message, Token, Vec3

Hsv = tuple[int, int, int]

HUE_MAX = 179  # OpenCV 8-bit hue


class HsvRange(Message):
    """Inclusive HSV box, as cv2.inRange takes it."""

    lower: Hsv
    upper: Hsv

    @model_validator(mode="after")
    def _ordered(self) -> HsvRange:
        for name, value in (("lower", self.lower), ("upper", self.upper)):
            h, s, v = value
            if not (0 <= h <= HUE_MAX and 0 <= s <= 255 and 0 <= v <= 255):
                raise ValueError(f"{name} {value} outside H 0..{HUE_MAX}, S/V 0..255")
        if any(lo > hi for lo, hi in zip(self.lower, self.upper)):
            raise ValueError(f"lower {self.lower} exceeds upper {self.upper}; a hue that wraps needs two ranges")
        return self


class ColorClass(Message):
    """One item class: the union of its HSV ranges (red wraps around hue 0, so it has two)."""

    ranges: list[HsvRange] = Field(min_length=1)
    display_bgr: tuple[int, int, int] = Field(description="color to draw this class with, OpenCV BGR order")


class ColorDictionary(Message):
    """The segmentation config: adding a class is adding an entry here."""

    classes: dict[str, ColorClass] = Field(min_length=1)
    min_blob_area: int = Field(gt=0, description="blobs with fewer pixels (after morphology) are noise")
    opening_kernel: int = Field(5, ge=1, description="side of the elliptic opening kernel [px]; removes specks")
    closing_kernel: int = Field(7, ge=1, description="side of the elliptic closing kernel [px]; fills small gaps")
    interior_erosion: int = Field(
        7, ge=1, description="side of the kernel that shrinks a blob before its depth is read, so edges do not count"
    )


class Detection(Message):
    """One book seen in one frame, as the paper's PointStamped plus what it was and how sure."""

    cls: str = Field(description="item class, a key of the color dictionary")
    position_base: Vec3 = Field(description="estimated book center in the robot base frame [m]")
    pixel: tuple[float, float] = Field(description="blob centroid (u, v) [px]")
    area: int = Field(gt=0, description="blob area [px]")
    confidence: float = Field(ge=0.0, le=1.0, description="blob rectangularity times the share of valid depth")
    pose: BookPose = Field(
        "upright",
        description="upright, or lying on its side (knocked over: its cloud as long as a book is tall along the row, and low)",
    )


class ArmMatch(Message):
    """The joint state a frame was seen from: the arm's two states around the frame's stamp, interpolated."""

    q: list[float]
    gap_s: float = Field(ge=0, description="the time between the two states [s]")
    moved_rad: float = Field(ge=0, description="the largest joint motion between them: a bound on the match's error")
    dq: list[float] | None = Field(
        None, description="the joint velocities there, interpolated alike [rad/s]; None where the arm sent none"
    )


class Detections(Message):
    """Published on `perception_detections` for every processed frame."""

    frame_id: int
    sim_time: float
    detections: list[Detection]
    arm_match: ArmMatch | None = Field(
        None, description="how the arm's state was matched to the frame; None: the frame had no stamp (its own q)"
    )


class SegmentationMasks(Message):
    """Published on `perception_masks` for every processed frame: the class each pixel was segmented
    as, after morphology (for the recorder). `labels` is height x width uint8: 0 for no class, i for
    `classes[i - 1]`."""

    wire_format: ClassVar[str] = "msgpack"

    frame_id: int
    sim_time: float
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    classes: list[str] = Field(max_length=255)
    labels: bytes

    @model_validator(mode="after")
    def _size(self) -> SegmentationMasks:
        if len(self.labels) != self.width * self.height:
            raise ValueError(f"labels has {len(self.labels)} bytes, expected {self.width * self.height}")
        return self


class ScanRequest(Message):
    """Capture one frame from the arm's current pose and update the given shelf rows from it.

    The executive moves the arm to a view pose first (perception never moves the arm) and says
    which rows that view is for; rows it does not name keep their previous state.
    """

    rows: list[int] = Field(min_length=1, description="shelf rows (0 = top) this view covers")


class ShelfQuery(Message):
    """Ask for the latest shelf state."""


AnomalyKind = Literal["two_in_slot", "between_slots", "unknown_occupied", "outside_shelf", "lying"]
BookPose = Literal["upright", "lying"]


class Anomaly(Message):
    """Something the scan saw that does not fit 'one known book per slot or empty'."""

    kind: AnomalyKind
    slot: int = Field(ge=0, description="the slot concerned; for between_slots and outside_shelf the nearest one")
    classes: list[str] = Field(default_factory=list, description="classes of the detections involved")
    positions: list[Vec3] = Field(default_factory=list, description="their positions in the base frame [m]")
    detail: str


class PerceivedBook(Message):
    """A book of a known class that a slot holds, where perception saw it (motion's obstacle, the pick's target)."""

    slot: int = Field(ge=0)
    cls: str
    center: FiniteVec3 = Field(description="the book's center in the base frame [m]")
    size: FiniteVec3 = Field(description="thickness (along the row), depth, height of a book of its class [m]")


class BookOffset(Message):
    """Where a detected book is against the slot it is nearest: detected center minus that slot's center."""

    slot: int = Field(ge=0)
    cls: str
    offset: FiniteVec3 = Field(description="base frame [m]")


class MountCheck(Message):
    """The books the latest scan of each row saw, against the shelf's geometry. A camera mount that is
    off shifts every perceived book alike (and, far enough off, leaves no row readable); a book a person
    or the robot set down a little off centre moves alone."""

    books: int = Field(ge=0, description="books whose offsets were compared")
    shift_mm: FiniteVec3 = Field(description="median offset of the books [mm]")
    shift_norm_mm: float = Field(ge=0)
    agreeing: int = Field(ge=0, description="books whose offset is close to the median offset")
    unreadable_rows: list[int] = Field(default_factory=list, description="rows whose scan had anomalies")
    shifted: bool = Field(description="the books agree on a shift beyond the threshold")
    unreadable: bool = Field(description="no row of the shelf could be read")
    detail: str

    @property
    def drift(self) -> bool:
        return self.shifted or self.unreadable


class ShelfState(Message):
    """The shelf as last scanned: one token per slot plus what did not fit.

    A slot named in an anomaly has token None but is not free: trust `slots` only when `ok`.
    """

    slots: list[Token]
    anomalies: list[Anomaly] = Field(default_factory=list)
    rows_scanned: list[int] = Field(description="rows with at least one scan; the others are unknown, token None")
    frame_ids: dict[int, int] = Field(default_factory=dict, description="row -> id of the frame it was last seen in")
    ok: bool = Field(description="every row was scanned and nothing anomalous was seen")
    books: list[PerceivedBook] = Field(default_factory=list, description="the book in each slot whose token is a class")
    mount_check: MountCheck | None = Field(
        None, description="the books seen against the shelf geometry (a camera mount check)"
    )
    capture_s: float = Field(
        0.0,
        ge=0,
        description="the robot time this reply's captures took: a frame period for each frame taken (0: no capture)",
    )


class RowFrameRequest(Message):
    """Ask for the latest frame a scan captured of one shelf row, with its detections drawn on it."""

    row: int = Field(ge=0, description="shelf row, 0 = top")


class RowFrameReply(Message):
    """The answer to `perception_frame`: `seen` false (and no image) until a scan has covered the row.
    The image is the colour frame with each class's segmented outline, the detections' centres and their
    class and confidence drawn on it, encoded as `media_type`."""

    wire_format: ClassVar[str] = "msgpack"

    row: int = Field(ge=0)
    seen: bool
    frame_id: int | None = None
    sim_time: float | None = None
    media_type: Literal["image/jpeg"] = "image/jpeg"
    width: int = Field(0, ge=0)
    height: int = Field(0, ge=0)
    image: bytes = b""
    detections: list[Detection] = Field(default_factory=list, description="what the frame's processing found, as drawn")

    @model_validator(mode="after")
    def _image_iff_seen(self) -> RowFrameReply:
        if self.seen != bool(self.image) or self.seen != (self.frame_id is not None):
            raise ValueError("a seen row has a frame id and an image; an unseen one neither")
        return self
