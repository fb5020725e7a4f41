"""The board family's factory: the member detector for a board file's ``kind``. It sits above
the members (each imports only the interface, :mod:`.base`), so that no member imports
another and the interface imports none of them."""

from __future__ import annotations

from viscal.vision.camera import PinholeCamera
from viscal.vision.targets.base import BoardTarget
from viscal.vision.targets.geometry import BoardGeometry


def make_target(board: BoardGeometry, camera: PinholeCamera, **options) -> BoardTarget:
    """The detector of ``board.kind`` (options: see :class:`BoardTarget` and the member)."""
    if board.kind == "chessboard":
        from viscal.vision.targets.chessboard import Chessboard as cls
    elif board.kind == "charuco":
        from viscal.vision.targets.charuco import Charuco as cls
    else:  # grid, marker (a 1 x 1 grid)
        from viscal.vision.targets.grid import MarkerGrid as cls
    return cls(board, camera, **options)
