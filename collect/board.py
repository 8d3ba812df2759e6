"""The ChArUco calibration board: its definition, the printable image and the world frame it defines.

Board frame (OpenCV's): origin at the outer top-left corner of the printed
board, x along the squares to the right, y down the page, z into the board.
The world frame is the board lying face up on the table: same origin,
``x_w = x_b``, ``y_w = -y_b``, ``z_w = -z_b`` (z up), i.e. a 180 degree
rotation about x. The default board (7 x 5 squares of 40 mm, 30 mm
DICT_5X5_100 markers, 28 x 20 cm) fits an A4 page; its dictionary differs
from the box's (DICT_4X4_50) so the two never get confused.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError

#: Board frame -> world frame rotation (board face up on the table).
R_WORLD_BOARD = np.diag([1.0, -1.0, -1.0])


#: the print resolutions a printable sheet (board or box faces) is drawn at [dots per inch]
DPI_RANGE = (72, 1200)
#: the image files a printable board is written as
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")


def check_dpi(dpi: int) -> None:
    """DataError unless ``dpi`` lies in :data:`DPI_RANGE`."""
    if not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        raise DataError(f"dpi must be between {DPI_RANGE[0]} and {DPI_RANGE[1]}, got {dpi}")


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares`` (columns, rows), square and marker sides in metres, marker dictionary."""

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise DataError("a ChArUco board needs at least 3 x 3 squares")
        if not 0 < self.marker_m < self.square_m:
            raise DataError("marker_m must be positive and smaller than square_m")
        import cv2

        if not hasattr(cv2.aruco, self.dictionary):
            raise DataError(f"unknown marker dictionary {self.dictionary!r} (e.g. DICT_5X5_100)")
        n_markers = (self.squares_x * self.squares_y) // 2
        available = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if n_markers > available:
            raise DataError(f"{self.dictionary} has too few markers for a {self.squares_x}x{self.squares_y} board")

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the chequered area, metres."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BoardSpec":
        try:
            return cls(int(d["squares_x"]), int(d["squares_y"]), float(d["square_m"]), float(d["marker_m"]),
                       str(d["dictionary"]))
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(f"malformed board definition: {e}") from e


def make_board(spec: BoardSpec):
    """The ``cv2.aruco.CharucoBoard`` of ``spec``."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m, dictionary)


def board_texture(spec: BoardSpec, px_per_m: float) -> np.ndarray:
    """(H, W) uint8 image of the chequered area at ``px_per_m``; pixel (u, v) covers board
    point ((u + 0.5) / px_per_m, (v + 0.5) / px_per_m) metres."""
    w, h = spec.size_m
    size = (int(round(w * px_per_m)), int(round(h * px_per_m)))
    return make_board(spec).generateImage(size, marginSize=0, borderBits=1)


def printable_image(spec: BoardSpec, dpi: int = 300, margin_mm: float = 10.0) -> np.ndarray:
    """(H, W) uint8 printable board at true scale for ``dpi`` with a white margin and a caption."""
    import cv2

    check_dpi(dpi)
    px_per_m = dpi / 0.0254
    tex = board_texture(spec, px_per_m)
    m = int(round(margin_mm / 1000 * px_per_m))
    page = np.full((tex.shape[0] + 2 * m + m, tex.shape[1] + 2 * m), 255, np.uint8)
    page[m:m + tex.shape[0], m:m + tex.shape[1]] = tex
    caption = (f"ChArUco {spec.squares_x}x{spec.squares_y}, square {spec.square_m * 1000:.1f} mm, "
               f"marker {spec.marker_m * 1000:.1f} mm, {spec.dictionary}; print at {dpi} dpi, 100% scale")
    scale = max(m / 60.0, 0.3)
    cv2.putText(page, caption, (m, page.shape[0] - m // 2), cv2.FONT_HERSHEY_SIMPLEX, scale, 0,
                max(1, int(scale * 2)), cv2.LINE_AA)
    return page


def write_printable(spec: BoardSpec, path: str | Path, dpi: int = 300) -> Path:
    """Write the printable board image (PNG with its dpi) and return the path."""
    import cv2

    path = Path(path)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise DataError(f"board image must be .png or .tif, got {path.name}")
    img = printable_image(spec, dpi)
    if not cv2.imwrite(str(path), img):
        raise DataError(f"cannot write {path}")
    return path


def corners_board_frame(spec: BoardSpec) -> np.ndarray:
    """(N, 3) ChArUco inner-corner positions in the board frame, metres, in OpenCV id order."""
    return np.asarray(make_board(spec).getChessboardCorners(), dtype=float).reshape(-1, 3)


def board_to_world(points_b: np.ndarray) -> np.ndarray:
    """(..., 3) board-frame points -> world frame (board face up on the table, z up)."""
    return np.asarray(points_b, dtype=float) @ R_WORLD_BOARD.T
