"""binsight: synthetic bin-picking datasets, keypoint networks and reliable multi-view 6D poses."""

import os

# OpenCV reads and writes EXR only when this is set before cv2 is first imported.
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

__all__ = ["__version__"]

try:
    from importlib.metadata import version as _version

    __version__ = _version("binsight")
except Exception:  # running from a source tree without an install
    __version__ = "0.0.0+source"
