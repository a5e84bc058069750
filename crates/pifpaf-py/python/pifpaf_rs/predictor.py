"""``Predictor``: openpifpaf's ``openpifpaf.Predictor``, names, arguments and results alike."""

import os

import numpy as np

from . import _native


def _device(device):
    """A device as pifpaf names it: ``'cpu'``, ``'cuda'``, ``'cuda:1'``, ``'vulkan'``, ...;
    a ``torch.device`` gives its ``str``."""
    return 'cpu' if device is None else str(device)


class Predictor:
    """Poses from images with a network and its decoder, as ``openpifpaf.Predictor``.

    Configure it as openpifpaf's users do, through class attributes set before constructing
    (``Predictor.long_edge = 401``), or through the arguments here. Every result is
    ``(predictions, gt_anns, meta)``: the image's ``Annotation``s in its own pixels (their
    ``json_data()`` dicts with ``json_data=True``), an empty ground-truth list, and the image's
    meta (``offset``, ``scale``, ``width_height``, ``hflip``, ``dataset_index``, and
    ``file_name`` for files).

    Decoder options are keyword arguments with openpifpaf's names: ``seed_threshold``,
    ``instance_threshold``, ``keypoint_threshold``, ``keypoint_threshold_rel``, ``cif_th``,
    ``caf_th``, ``force_complete_pose``, ``force_complete_caf_th``, ``connection_method``
    (``'blend'`` or ``'max'``), ``greedy``, ``no_reverse_match`` and the ``ablation_*`` flags.
    """

    batch_size = 1  #: images per network batch; above 1 needs ``long_edge``
    device = 'cpu'  #: ``'cpu'``, ``'cuda'``, ``'vulkan'``, ``'wgpu'``, ``'auto'`` (as built)
    long_edge = None  #: rescale each image's long edge to this many pixels
    loader_workers = None  #: accepted for openpifpaf's code; the reader is one thread
    fast_rescaling = True  #: accepted for openpifpaf's code; rescaling is openpifpaf's fast one

    def __init__(self, checkpoint=None, head_metas=None, *, json_data=False,
                 visualize_image=False, visualize_processed_image=False,
                 long_edge=None, device=None, batch_size=None, dense_connections=False,
                 **decoder):
        if head_metas is not None:
            raise ValueError('head_metas: pifpaf reads the head metas from the checkpoint')
        if visualize_image or visualize_processed_image:
            raise ValueError('visualize_image: pifpaf_rs does not draw; use `pifpaf predict --image-output`')
        if long_edge is not None:
            self.long_edge = long_edge
        if device is not None:
            self.device = device
        if batch_size is not None:
            self.batch_size = batch_size
        self.checkpoint = 'shufflenetv2k16' if checkpoint is None else os.fspath(checkpoint)
        self.json_data = json_data
        self._native = _native.NativePredictor(
            self.checkpoint, device=_device(self.device), long_edge=self.long_edge,
            batch_size=self.batch_size, dense_connections=dense_connections, decoder=decoder)
        self.last_nn_time = 0.0
        self.last_decoder_time = 0.0
        self.total_nn_time = 0.0
        self.total_decoder_time = 0.0
        self.total_images = 0

    @classmethod
    def cli(cls, parser, *, skip_batch_size=False, skip_loader_workers=False):
        """Add openpifpaf's Predictor command line arguments to an ``argparse`` parser:
        ``--batch-size`` and ``--loader-workers`` (unless skipped), ``--long-edge`` and
        ``--precise-rescaling``."""
        group = parser.add_argument_group('Predictor')
        if not skip_batch_size:
            group.add_argument('--batch-size', default=cls.batch_size, type=int,
                               help='processing batch size')
        if not skip_loader_workers:
            group.add_argument('--loader-workers', default=cls.loader_workers, type=int,
                               help='accepted for openpifpaf; the reader is one thread')
        group.add_argument('--long-edge', default=cls.long_edge, type=int,
                           help='rescale the long side of the image (aspect ratio maintained)')
        group.add_argument('--precise-rescaling', dest='fast_rescaling', default=True,
                           action='store_false', help='accepted for openpifpaf; rescaling is its fast one')

    @classmethod
    def configure(cls, args):
        """Set the class attributes from parsed arguments, as openpifpaf's
        ``Predictor.configure`` (``device`` where the arguments have one)."""
        cls.batch_size = getattr(args, 'batch_size', cls.batch_size)
        cls.device = getattr(args, 'device', cls.device)
        cls.fast_rescaling = getattr(args, 'fast_rescaling', cls.fast_rescaling)
        cls.loader_workers = getattr(args, 'loader_workers', cls.loader_workers)
        cls.long_edge = getattr(args, 'long_edge', cls.long_edge)

    def _result(self, annotations, meta, nn_time, decoder_time):
        self.last_nn_time, self.last_decoder_time = nn_time, decoder_time
        self.total_nn_time += nn_time
        self.total_decoder_time += decoder_time
        self.total_images += 1
        if self.json_data:
            annotations = [ann.json_data() for ann in annotations]
        return annotations, [], meta

    def numpy_image(self, image):
        """Predict from an H x W x 3 uint8 RGB numpy array (read where it lies when it is
        C-contiguous, with the GIL released: another thread must not change it meanwhile)."""
        return next(iter(self.numpy_images([image])))

    def numpy_images(self, numpy_images):
        """Predict from numpy images (a generator)."""
        for index, image in enumerate(numpy_images):
            annotations, meta, nn_time, decoder_time = self._native.numpy_image(image)
            meta['dataset_index'] = index
            yield self._result(annotations, meta, nn_time, decoder_time)

    def pil_image(self, image):
        """Predict from a Pillow image."""
        return next(iter(self.pil_images([image])))

    def pil_images(self, pil_images):
        """Predict from Pillow images (a generator)."""
        return self.numpy_images(np.asarray(image.convert('RGB')) for image in pil_images)

    def image(self, file_name):
        """Predict from an image file name."""
        return next(iter(self.images([file_name])))

    def images(self, file_names):
        """Predict from image files (a generator): read, run and decoded in overlapping
        stages, batches of ``batch_size``."""
        file_names = [os.fspath(name) for name in file_names]
        for index, (annotations, meta, nn_time, decoder_time) in self._native.paths(file_names):
            meta['dataset_index'] = index
            meta['file_name'] = file_names[index]
            yield self._result(annotations, meta, nn_time, decoder_time)

    def image_file(self, file_pointer):
        """Predict from an open image file."""
        return self.numpy_image(_native.decode_image(file_pointer.read(), getattr(file_pointer, 'name', 'image')))
