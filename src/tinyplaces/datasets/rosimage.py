"""ROS camera messages as frames: ``sensor_msgs/Image`` and ``sensor_msgs/CompressedImage``.

Both a bag's messages (deserialized by the ``rosbags`` library) and a live node's (``rospy``)
have the same fields, so one function serves both: :func:`message_frame` turns a message
into what the tiny-image code decodes, without temporary files:

- ``CompressedImage`` (JPEG or PNG): its ``data`` bytes, which go through the same
  decoder as an image file's bytes (the JPEG reduced-scale fast path included), so a
  message holding a file's bytes gives that file's tiny image bit for bit;
- ``Image``: the decoded frame as a PIL image of the mode its lossless file would decode
  to (``L``, ``I;16``, ``RGB``, ``RGBA``), built from the message's rows. ``mono16`` is
  16-bit gray and is scaled like a 16-bit file (``v / 257``, see
  :func:`tinyplaces.preprocessing.tiny.gray_levels`), never clipped.

Encodings read (names of ``sensor_msgs/image_encodings``)::

    mono8  mono16  rgb8  bgr8  rgba8  bgra8

Any other encoding (``bayer_*``, ``yuv422``, ``32FC1`` depth, ``16UC1``...) is refused,
naming it: guessing its white level or colour layout would give tiny images of something
else. ``CompressedImage`` formats naming ``compressedDepth`` (depth maps) are refused too.
"""

import numpy as np

from tinyplaces.exceptions import InputError

__all__ = ["COMPRESSED_TYPE", "ENCODINGS", "IMAGE_TYPE", "image_message_problem",
           "message_frame", "raw_image"]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"

# encoding -> (bytes per channel, channels, channel order to R, G, B[, A], PIL mode)
ENCODINGS = {
    "mono8": (1, 1, None, "L"),
    "8uc1": (1, 1, None, "L"),       # what some drivers call mono8
    "mono16": (2, 1, None, "I;16"),
    "rgb8": (1, 3, None, "RGB"),
    "bgr8": (1, 3, [2, 1, 0], "RGB"),
    "rgba8": (1, 4, None, "RGBA"),
    "bgra8": (1, 4, [2, 1, 0, 3], "RGBA"),
}


def _is_compressed(msg):
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def image_message_problem(msg):
    """Why tinyplaces cannot read the image message ``msg``, or None.

    ``msg`` is a ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` (any object with
    their fields). Checks the encoding (``Image``) or the format (``CompressedImage``:
    JPEG or PNG, or empty, when the bytes tell); the pixel data are checked when the
    frame is decoded.
    """
    if _is_compressed(msg):
        fmt = str(msg.format).strip().lower()
        if "compresseddepth" in fmt or (fmt and not any(k in fmt for k in
                                                        ("jpeg", "jpg", "png"))):
            return (f"CompressedImage format {msg.format!r} is not read; tinyplaces reads "
                    "JPEG and PNG camera images")
        return None
    enc = str(msg.encoding).strip().lower()
    if enc not in ENCODINGS:
        names = (e.upper() if e[0].isdigit() else e for e in ENCODINGS)   # 8UC1
        return (f"Image encoding {msg.encoding!r} is not read; the encodings read are "
                f"{', '.join(names)}")
    return None


def raw_image(msg):
    """A ``sensor_msgs/Image`` -> the PIL image its lossless file would decode to.

    Rows are ``step`` bytes apart (padding after ``width`` pixels is dropped);
    ``is_bigendian`` gives the byte order of ``mono16``. Raises ``ValueError`` when the
    data are shorter than ``height * step`` or ``step`` is shorter than a row.
    """
    from PIL import Image

    enc = str(msg.encoding).strip().lower()
    if enc not in ENCODINGS:
        raise InputError(f"Image encoding {msg.encoding!r} is not read; the encodings read "
                         f"are {', '.join(ENCODINGS)}.")
    size, channels, order, mode = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(msg.data, dtype=np.uint8)  # bytes (rospy) or uint8 array (rosbags)
    row = w * channels * size
    if h <= 0 or w <= 0:
        raise InputError(f"Image message of {w}x{h} pixels holds no frame.")
    if step < row or data.size < h * step:
        raise InputError(f"Image message ({enc}, {w}x{h}) is truncated or malformed: step "
                         f"{step} (a row needs {row} bytes), {data.size} data bytes (needs "
                         f"{h * step}).")
    rows = data[:h * step].reshape(h, step)[:, :row]  # (h, row bytes)
    if size == 2:
        dtype = ">u2" if msg.is_bigendian else "<u2"
        arr = rows.copy().view(dtype).reshape(h, w).astype(np.uint16)  # (h, w)
        return Image.fromarray(arr)  # "I;16"
    arr = rows.reshape(h, w, channels) if channels > 1 else rows  # (h, w[, c])
    if order is not None:
        arr = arr[..., order]
    im = Image.fromarray(np.ascontiguousarray(arr))
    assert im.mode == mode, (im.mode, mode)
    return im


def message_frame(msg):
    """What the tiny-image decoder reads for a camera message: the encoded bytes of a
    ``CompressedImage``, or the decoded PIL image of an ``Image`` (:func:`raw_image`)."""
    if _is_compressed(msg):
        data = msg.data
        return data if isinstance(data, bytes) else np.asarray(data, dtype=np.uint8).tobytes()
    return raw_image(msg)
