"""pifpaf_rs against openpifpaf 0.13.11 in one Python process, on the same images, checkpoint
and fields: the speed of ``Predictor.numpy_image`` and of ``decode``, and the parity of a
program written for ``openpifpaf.Predictor`` run with ``import pifpaf_rs as openpifpaf``.

  REF/bin/python reference/bench_python.py [--checkpoint C] [--images N] [--rounds 5]

The checkpoint defaults to the detector fixture (a ShuffleNetV2K16 whose heads were fitted to
six coco-mini images, so that there are poses to compare), the images to those six and the
first coco-mini val images; the parity at long edge 321, the timing at the images' own size
(``long_edge`` None, openpifpaf's default).

Both sides get 2 threads (torch's, rayon's). Each measurement runs the sides alternately
``--rounds`` times (5: on the noisy 2-core VM three rounds gave ratios from 1.19x to 1.56x for
one build) and keeps each side's fastest; the ratio is openpifpaf's time over ours.
"""
import argparse
import copy
import glob
import json
import os
import sys
import time

import numpy as np
import PIL.Image
import torch

# openpifpaf's fast rescaling (`RescaleAbsolute(fast=True)`, its Predictor's) resizes with OpenCV
# wherever `cv2` imports (reference/bench_video.sh installs it for openpifpaf.video) and with
# Pillow otherwise, as the fixtures were made and as pifpaf does: keep openpifpaf on Pillow.
sys.modules['cv2'] = None
import openpifpaf  # noqa: E402
from openpifpaf.plugins.coco import CocoKp  # noqa: E402
import pifpaf_rs  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.join(HERE, '..', '..', 'shared')


def program(module, checkpoint, arrays):
    """What an openpifpaf user writes: a predictor configured by its class attributes (at the
    detector fixture's long edge, 321), its annotations' JSON, and the images' meta."""
    module.Predictor.long_edge = 321
    predictor = module.Predictor(checkpoint=checkpoint)
    module.Predictor.long_edge = None
    out, metas = [], []
    for array in arrays:
        predictions, _, meta = predictor.numpy_image(array)
        out.append([ann.json_data() for ann in predictions])
        metas.append(meta)
        assert meta['width_height'][0] == array.shape[1]
    return out, metas


def same_meta(a, b):
    """The same keys, the same offset, scale and valid area (to 1e-4 px), rotation and flip."""
    return (set(a) == set(b) and a['rotation'] == b['rotation'] and a['hflip'] == b['hflip']
            and all(np.allclose(a[k], b[k], atol=1e-4) for k in ('offset', 'scale', 'valid_area', 'width_height')))


def same(a, b, tolerance=1.0):
    """Poses equal: visible keypoints within `tolerance` px, scores within 0.01."""
    if len(a) != len(b):
        return False
    for p, q in zip(a, b):
        x, y = np.array(p['keypoints']).reshape(-1, 3), np.array(q['keypoints']).reshape(-1, 3)
        if abs(p['score'] - q['score']) > 0.01 or not np.array_equal(x[:, 2] > 0, y[:, 2] > 0):
            return False
        visible = y[:, 2] > 0
        if np.any(np.hypot(*(x[visible, :2] - y[visible, :2]).T) > tolerance):
            return False
    return True


def fastest(rounds, *sides):
    best = [float('inf')] * len(sides)
    for _ in range(rounds):
        for i, side in enumerate(sides):
            start = time.perf_counter()
            side()
            best[i] = min(best[i], time.perf_counter() - start)
    return best


def openpifpaf_decoder(parser):
    metas = [copy.deepcopy(m) for m in CocoKp().head_metas[:2]]
    for i, m in enumerate(metas):
        m.base_stride, m.upsample_stride, m.head_index = 16, 2, i
    openpifpaf.decoder.configure(parser.parse_args([]))
    return openpifpaf.decoder.CifCaf(metas[:1], metas[1:])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--checkpoint',
                        default=os.path.join(SHARED, 'reference/fixtures/detector/shufflenetv2k16-detector.pkl'))
    parser.add_argument('--images', type=int, default=10,
                        help="images: the detector fixture's six, then coco-mini val images")
    parser.add_argument('--rounds', type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(2)
    os.environ.setdefault('RAYON_NUM_THREADS', '2')
    torch.ops.openpifpaf.set_quiet(True)

    with open(os.path.join(SHARED, 'reference/fixtures/detector/meta.json')) as f:
        ids = json.load(f)['ids']
    paths = [os.path.join(SHARED, f'data/coco-mini/train2017/{i:012}.jpg') for i in ids]
    paths = (paths + sorted(glob.glob(os.path.join(SHARED, 'data/coco-mini/val2017/*.jpg'))))[:args.images]
    arrays = [np.asarray(PIL.Image.open(p).convert('RGB')) for p in paths]

    # parity: one program, both imports
    theirs, their_metas = program(openpifpaf, args.checkpoint, arrays)
    ours, our_metas = program(pifpaf_rs, args.checkpoint, arrays)
    agree = sum(same(a, b) for a, b in zip(ours, theirs))
    n_poses = sum(len(t) for t in theirs)
    metas_agree = sum(same_meta(a, b) for a, b in zip(our_metas, their_metas))
    print(f'parity: {agree} of {len(paths)} images give the same poses ({n_poses} poses in all), '
          f'{metas_agree} the same meta')

    # Predictor.numpy_image
    reference = openpifpaf.Predictor(checkpoint=args.checkpoint)
    mine = pifpaf_rs.Predictor(checkpoint=args.checkpoint)
    reference.numpy_image(arrays[0])
    mine.numpy_image(arrays[0])
    t_ours, t_theirs = fastest(args.rounds, lambda: [mine.numpy_image(a) for a in arrays],
                               lambda: [reference.numpy_image(a) for a in arrays])
    print(f'Predictor.numpy_image, {len(arrays)} images: pifpaf_rs {1000 * t_ours / len(arrays):.1f} ms, '
          f'openpifpaf {1000 * t_theirs / len(arrays):.1f} ms per image, ratio {t_theirs / t_ours:.2f}x')

    # decode on the decoder fixture's fields
    decoder_parser = argparse.ArgumentParser()
    openpifpaf.decoder.cli(decoder_parser)
    decoder = openpifpaf_decoder(decoder_parser)
    native = pifpaf_rs.Decoder(dataset='cocokp', stride=8)
    cases = sorted(glob.glob(os.path.join(SHARED, 'reference/fixtures/decoder/val-clean/*/fields.npz')))
    fields = [np.load(f) for f in cases]
    fields = [(f['cif'], f['caf']) for f in fields]
    tensors = [(torch.from_numpy(c), torch.from_numpy(a)) for c, a in fields]
    t_ours, t_theirs = fastest(args.rounds, lambda: [native.decode(c, a) for c, a in fields],
                               lambda: [decoder([c, a]) for c, a in tensors])
    decoded_same = sum(
        same([p.json_data() for p in native.decode(c, a)], [p.json_data() for p in decoder([tc, ta])], 0.5)
        for (c, a), (tc, ta) in zip(fields, tensors))
    print(f'decode, {len(fields)} field sets: pifpaf_rs {1000 * t_ours / len(fields):.2f} ms, '
          f'openpifpaf {1000 * t_theirs / len(fields):.2f} ms per image, ratio {t_theirs / t_ours:.2f}x '
          f'({decoded_same} of {len(fields)} decode to the same poses)')
    print(json.dumps({'device': 'cpu', 'images': len(arrays), 'rounds': args.rounds}))


if __name__ == '__main__':
    main()
