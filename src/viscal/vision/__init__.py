"""Vision: cameras and stereo rigs, depth images, stereo depth, and the BallFinder.

All units SI (m, rad); pixel coordinates in px. The eye frame is the (left) camera's optical
frame: x right, y down, z forward. Depth maps hold z in metres, NaN = no data.
"""

from viscal.vision.ballfinder import (BallFinder, BallFinderParams, BallResult,
                                      DepthNoiseModel, find_ball)
from viscal.vision.camera import (PinholeCamera, StereoRig, from_camera_info, load_camera,
                                  load_stereo_rig, save_camera)
from viscal.vision.depth import (SGBMParams, compute_disparity, read_depth, stereo_depth,
                                 write_depth)

__all__ = ["BallFinder", "BallFinderParams", "BallResult", "DepthNoiseModel", "find_ball",
           "PinholeCamera", "StereoRig", "from_camera_info", "load_camera", "load_stereo_rig",
           "save_camera", "SGBMParams", "compute_disparity", "read_depth", "stereo_depth",
           "write_depth"]
