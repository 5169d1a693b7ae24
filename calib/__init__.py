"""calib: targetless LiDAR-camera calibration from drive logs, around the CrossI2P network."""

__version__ = "0.1.0"
