"""``Tracker``: poses tracked over the frames of a video, as ``openpifpaf.video``."""

import os

import numpy as np

from . import _native
from .predictor import _device


class Tracker:
    """Online pose tracking: each frame's poses with their track ids (``Annotation.id_``).

    A tracking network (``tshufflenetv2k30``) is tracked with
    openpifpaf's ``trackingpose`` decoder through its TCAF; any other network with
    ``posesimilarity``. Frames of one sequence go in order; ``reset()`` starts another.
    Results are ``(predictions, meta)`` per frame.
    """

    def __init__(self, checkpoint='tshufflenetv2k30', *, long_edge=None, device='cpu', **decoder):
        self.checkpoint = os.fspath(checkpoint)
        self._native = _native.NativeTracker(
            self.checkpoint, device=_device(device), long_edge=long_edge, decoder=decoder)

    def numpy_image(self, frame):
        """The next frame, an H x W x 3 uint8 RGB array."""
        return self._native.numpy_image(frame)

    def pil_image(self, frame):
        """The next frame, a Pillow image."""
        return self.numpy_image(np.asarray(frame.convert('RGB')))

    def images(self, file_names):
        """Frames from image files, in order (a generator)."""
        for index, file_name in enumerate(file_names):
            predictions, meta = self.numpy_image(_native.read_image(os.fspath(file_name)))
            meta['frame_index'] = index
            meta['file_name'] = os.fspath(file_name)
            yield predictions, meta

    def reset(self):
        """Starts a new sequence: no tracks, ids from 1 again."""
        self._native.reset()
