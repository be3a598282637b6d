"""Tiny images, ZCA whitening and the tiny-image store.

- :class:`TinyImages` (and :func:`tiny_image`, :func:`tiny_images`, :func:`tiny_frame`
  under it): frames (files, tar members, or a camera's full-size arrays) -> 32x24
  grayscale tiny images, (n, 768) float32 in [0, 1].
- :class:`ZCAWhitening`: centring and ZCA whitening.
- :func:`tinyfy` / :func:`open_store` / :class:`TinyStore`: a collection of frames ->
  uint8 tiny images + frame index + provenance on disk, rebuilt only when inputs change.
"""

from tinyplaces.preprocessing.store import TinyStore, open_store, tinyfy
from tinyplaces.preprocessing.tiny import (
    HEIGHT,
    WIDTH,
    area_weights,
    crop_box,
    mirror_images,
    tiny_frame,
    tiny_from_array,
    tiny_image,
    tiny_images,
)
from tinyplaces.preprocessing.tinyimages import TinyImages
from tinyplaces.preprocessing.whitening import ZCAWhitening

__all__ = ["HEIGHT", "WIDTH", "TinyImages", "TinyStore", "ZCAWhitening", "area_weights",
           "crop_box", "mirror_images", "open_store", "tiny_frame", "tiny_from_array", "tiny_image",
           "tiny_images", "tinyfy"]
