"""Reading a camera image from a file, with its size checked before it is decoded.

Decoding allocates width x height pixels before it looks at the data: a PNG of a few kilobytes
whose header says 20000 x 20000 takes 7.7 GB. So the header is read first and the image is
refused beyond :data:`executive.input_limits.MAX_IMAGE_PIXELS`; formats whose size cannot be
read from the header (anything but PNG, JPEG, BMP) are refused too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handloop.executive import input_limits


def read_gray(path: str | Path, error: type[Exception]) -> np.ndarray:
    """The image at ``path`` as 8-bit grey levels, or ``error`` naming the file and the reason."""
    import cv2  # heavy; only for reading images

    if not Path(path).is_file():
        raise error(f"{path}: no such image file")
    data = input_limits.read_limited(path, "MAX_IMAGE_FILE_BYTES", error)
    if input_limits.image_size(data) is None:
        raise error(f"{path}: not an image OpenCV can read (PNG, JPEG or BMP, whose size is checked before decoding)")
    input_limits.check_image(data, error, str(path))
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise error(f"{path}: not an image OpenCV can read")
    return img
