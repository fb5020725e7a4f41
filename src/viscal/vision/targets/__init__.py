"""Board targets: chessboard, ChArUco and ArUco/AprilTag marker grids detected in grey or
colour images, each giving the board pose in the camera frame with its 6x6 covariance.

Interface: :class:`BoardTarget` (``detect(image) -> BoardPose``), built for a board file by
``make_target(load_board(path), camera)``. Frames and parameterisation:
:mod:`.geometry` (board frame) and :mod:`.pnp` (pose, covariance). Units: m, rad, px.
"""

from viscal._lazy import lazy

__getattr__ = lazy(__name__, {
    **dict.fromkeys(("BoardGeometry", "load_board", "board_from_dict", "KINDS"), "geometry"),
    **dict.fromkeys(("BoardPose", "BoardTarget", "REASONS"), "base"),
    "make_target": "make",
    **dict.fromkeys(("solve_pose", "cramer_rao", "projection_jacobian"), "pnp")})

__all__ = ["BoardGeometry", "load_board", "board_from_dict", "KINDS", "BoardPose",
           "BoardTarget", "make_target", "REASONS", "solve_pose", "cramer_rao",
           "projection_jacobian"]
