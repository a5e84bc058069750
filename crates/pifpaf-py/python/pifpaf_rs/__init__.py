"""pifpaf for Python: openpifpaf's API on pifpaf, its Rust implementation.

Written for ``openpifpaf`` and switched by an import::

    import pifpaf_rs as openpifpaf

    predictor = openpifpaf.Predictor(checkpoint='shufflenetv2k16')
    predictions, gt_anns, meta = predictor.pil_image(image)
    for ann in predictions:
        print(ann.score, ann.data[:, :2], ann.json_data())

``decode`` turns fields computed by any runtime (ONNX Runtime, TensorRT) into poses;
``FieldTracker`` and ``Tracker`` track poses over frames; ``eval_coco``, ``eval_crowdpose``
and ``eval_wholebody`` score predictions. No torch is needed, and the GIL is released while
the Rust code works, so threads run in parallel.
"""

from ._native import (
    Annotation,
    Decoder,
    FieldTracker,
    __version__,
    decode,
    decode_image,
    eval_coco,
    eval_crowdpose,
    eval_wholebody,
    read_image,
)
from .predictor import Predictor
from .tracker import Tracker

__all__ = [
    'Annotation',
    'Decoder',
    'FieldTracker',
    'Predictor',
    'Tracker',
    '__version__',
    'decode',
    'decode_image',
    'eval_coco',
    'eval_crowdpose',
    'eval_wholebody',
    'read_image',
]
