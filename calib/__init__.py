"""calib: targetless LiDAR-camera calibration from drive logs, around the CrossI2P network."""

import os

# numpy's BLAS threads hurt far more than they help on calib's small (N, 3) x (3, 3) products: on a 2-core
# machine a 115k-point transform took 93 ms multithreaded and 2.4 ms on one thread. Users can still override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
