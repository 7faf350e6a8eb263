"""hipose-bop: reproducible HiPose (CVPR 2024) RGB-D 6DoF object pose estimation on BOP."""

__version__ = "0.1.0"
