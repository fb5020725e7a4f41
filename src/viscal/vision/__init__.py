"""Vision: cameras and stereo rigs, depth images, stereo depth, and the BallFinder.

All units SI (m, rad); pixel coordinates in px. The eye frame is the (left) camera's optical
frame: x right, y down, z forward. Depth maps hold z in metres, NaN = no data.
"""

from viscal._lazy import lazy

# imported on first use (numpy, OpenCV): `import viscal.vision.cli` stays light
__getattr__ = lazy(__name__, {
    **dict.fromkeys(("BallFinder", "BallFinderParams", "BallResult", "DepthNoiseModel",
                     "find_ball"), "ballfinder"),
    **dict.fromkeys(("PinholeCamera", "StereoRig", "from_camera_info", "load_camera",
                     "load_stereo_rig", "save_camera"), "camera"),
    **dict.fromkeys(("SGBMParams", "compute_disparity", "read_depth", "stereo_depth",
                     "write_depth"), "depth")})

__all__ = ["BallFinder", "BallFinderParams", "BallResult", "DepthNoiseModel", "find_ball",
           "PinholeCamera", "StereoRig", "from_camera_info", "load_camera", "load_stereo_rig",
           "save_camera", "SGBMParams", "compute_disparity", "read_depth", "stereo_depth",
           "write_depth"]
