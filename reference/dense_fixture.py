"""Oracle-field fixtures for openpifpaf's dense-connection decoder (CifCafDense),
and, with --no-dense, for its sparse CifCaf decoder under extra decoder flags.

Like the sparse decoder fixtures (shared/reference/decoder_fixture.py), but with
three heads, as openpifpaf's CocoKp data module builds them with
--cocokp-with-dense: cif (17 keypoints), caf (the 19 COCO skeleton connections)
and caf25 (the 25 extra connections of the dense COCO skeleton, paper Fig. 7b).
For each person image of a COCO keypoint annotation file, the three training
targets are made with openpifpaf's own Cif/Caf encoders (base stride 16,
upsample stride 2: stride 8), turned into the eval-mode head layout that the
decoder reads, optionally corrupted with seeded noise (the same corruption,
applied to each of the three fields in turn), decoded with openpifpaf's
CifCafDense decoder configured through openpifpaf's own decoder cli/configure
(--dense-connections, coupling 1.0 unless told) and scored with pycocotools.

--no-dense builds only the two heads CocoKp makes without --cocokp-with-dense,
cif and caf, and decodes them with openpifpaf's sparse CifCaf decoder (no
--dense-connections): the same oracle fields and noise procedure as the sparse
decoder fixtures (shared/reference/decoder_fixture.py). --decoder-args passes
any further openpifpaf decoder flags, one string split with shlex, e.g.
--decoder-args="--greedy --seed-threshold 0.3"; they are appended, in order,
to the flags this script gives openpifpaf.decoder.cli/configure, so a flag
given twice takes its last value there. Without --decoder-args the decoder is
configured exactly as before.

Written per image, in OUT/<image id>/:
  fields.npz    three float32 arrays, zero wherever the confidence is zero:
                cif   (17, 5, H, W): [b, c, x, y, s]                (x, y, s in field cells)
                caf   (19, 8, H, W): [b, c, x1, y1, x2, y2, s1, s2]
                caf25 (25, 8, H, W): same layout, dense connections in the
                                     order of DENSER_COCO_PERSON_CONNECTIONS
                                     (not with --no-dense: cif and caf only)
  decoded.json  the decoder's poses in field-input pixels (before un-padding):
                [{"keypoints": [x, y, c] * 17, "joint_scales": [...], "score": ...}]
  meta.json     stride, padding offset, rescale factor, image size, noise, seed,
                force_complete_pose, "dense_connections": true (false with
                --no-dense) and "decoder_args": the extra decoder flags as a
                list of strings ([] when none)
And in OUT/: predictions.json (COCO results format, original image pixels),
summary.json (pycocotools stats over the decoded images, decoder milliseconds
per image, the dense coupling and the caf25 skeleton, 1-based (null for both
with --no-dense), and "decoder_args").

Run with the reference environment's python (openpifpaf 0.13.11), one image
set at a time:
  python dense_fixture.py --annotations A.json --images DIR --out OUT \
      [--noise 0.0] [--seed 0] [--max-images N] [--dense-connections 1.0]
      [--no-dense] [--decoder-args="--greedy ..."]
e.g. the committed cases:
  python dense_fixture.py --annotations coco-mini/annotations/person_keypoints_val2017.json \
      --images coco-mini/val2017 --max-images 12 \
      --out fixtures/decoder-dense/val-dense-clean
  python dense_fixture.py ... --noise 0.3 --seed 0 --max-images 12 \
      --out fixtures/decoder-dense/val-dense-noise03
and the sparse decoder-option cases, e.g.
  python dense_fixture.py ... --no-dense --noise 0.3 --seed 0 --max-images 12 \
      --decoder-args="--greedy" --out fixtures/decoder-options/greedy
(fixtures/decoder-options/README.md lists them all).
"""
import argparse
import copy
import json
import os
import shlex
import time

import numpy as np
import PIL.Image
import torch

import openpifpaf
from openpifpaf import encoder, headmeta, transforms
from openpifpaf.plugins.coco import CocoKp


def metas(dense=True):
    """cif, caf and caf25 head metas as CocoKp makes them with --cocokp-with-dense.

    With dense=False: cif and caf, as CocoKp makes them without it."""
    parser = argparse.ArgumentParser()
    CocoKp.cli(parser)
    args = parser.parse_args((['--cocokp-with-dense'] if dense else []) + ['--cocokp-upsample', '2'])
    args.debug = False
    args.pin_memory = False
    CocoKp.configure(args)
    datamodule = CocoKp()
    head_metas = [copy.deepcopy(m) for m in datamodule.head_metas]
    assert [m.name for m in head_metas] == ['cif', 'caf', 'caf25'][:3 if dense else 2], head_metas
    for i, m in enumerate(head_metas):
        m.base_stride = 16  # as the network's base net sets it
        m.head_index = i
        assert m.upsample_stride == 2 and m.stride == 8
    if dense:
        assert isinstance(head_metas[2], headmeta.Caf) and len(head_metas[2].skeleton) == 25
    return head_metas


def to_eval_layout(target, n_vectors):
    """Encoder target (c, vectors, scales... with NaN) -> head eval layout [b, c, ...]."""
    target = target.numpy()
    h, w = target.shape[-2:]
    iy, ix = np.mgrid[0:h, 0:w].astype(np.float32)
    if n_vectors == 1:  # cif target: c, dx, dy, b, s
        out = np.zeros((target.shape[0], 5, h, w), dtype=np.float32)
        out[:, 0] = np.nan_to_num(target[:, 3])
        out[:, 1] = np.nan_to_num(target[:, 0])
        out[:, 2] = np.nan_to_num(target[:, 1]) + ix
        out[:, 3] = np.nan_to_num(target[:, 2]) + iy
        out[:, 4] = np.nan_to_num(target[:, 4])
    else:  # caf target: c, dx1, dy1, dx2, dy2, b1, b2, s1, s2
        out = np.zeros((target.shape[0], 8, h, w), dtype=np.float32)
        out[:, 0] = np.nan_to_num(target[:, 5])
        out[:, 1] = np.nan_to_num(target[:, 0])
        out[:, 2] = np.nan_to_num(target[:, 1]) + ix
        out[:, 3] = np.nan_to_num(target[:, 2]) + iy
        out[:, 4] = np.nan_to_num(target[:, 3]) + ix
        out[:, 5] = np.nan_to_num(target[:, 4]) + iy
        out[:, 6] = np.nan_to_num(target[:, 7])
        out[:, 7] = np.nan_to_num(target[:, 8])
    # the decoder never reads a cell whose confidence is zero: zero it whole
    out *= (out[:, 1:2] > 0.0)
    return out


def corrupt_field(field, noise, rng):
    """Seeded noise, in place: confidence jitter, false positives, regression jitter.

    The same procedure as the sparse decoder fixtures, for one field."""
    c = field[:, 1]
    active = c > 0.0
    c *= np.clip(1.0 - noise * rng.random(c.shape, dtype=np.float32), 0.0, 1.0)
    spurious = rng.random(c.shape, dtype=np.float32) < 0.02 * noise
    c[spurious] = np.maximum(c[spurious], rng.random(int(spurious.sum()), dtype=np.float32))
    n_reg = 2 if field.shape[1] == 5 else 4
    iy, ix = np.mgrid[0:c.shape[1], 0:c.shape[2]].astype(np.float32)
    for k in range(n_reg):
        reg = field[:, 2 + k]
        grid = (ix if k % 2 == 0 else iy)[None].repeat(c.shape[0], 0)
        reg[spurious & ~active] = grid[spurious & ~active]
        reg[active | spurious] += noise * rng.normal(
            size=int((active | spurious).sum())).astype(np.float32)
    # spurious cells regress nowhere in particular and have a small scale
    for k in range(n_reg):
        field[:, 2 + k][spurious] += 3.0 * rng.normal(size=int(spurious.sum())).astype(np.float32)
    for k in range(2 + n_reg, field.shape[1]):
        field[:, k][spurious] = np.maximum(field[:, k][spurious], 1.0)
    return field


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    parser.add_argument('--annotations', required=True)
    parser.add_argument('--images', required=True)
    parser.add_argument('--out', required=True)
    parser.add_argument('--noise', type=float, default=0.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--max-images', type=int, default=0,
                        help='only the first N person images by sorted id (0: all)')
    parser.add_argument('--dense-connections', type=float, default=1.0,
                        help='dense coupling passed to openpifpaf --dense-connections')
    parser.add_argument('--long-edge', type=int, default=0,
                        help='rescale the long edge first (0: keep the image size)')
    parser.add_argument('--force-complete-pose', action='store_true')
    parser.add_argument('--no-dense', dest='dense', action='store_false',
                        help='only cif and caf, decoded by the sparse CifCaf decoder')
    parser.add_argument('--decoder-args', default='',
                        help='extra openpifpaf decoder flags, one string split with shlex, '
                             'appended to those given to openpifpaf.decoder.cli/configure')
    args = parser.parse_args()
    if args.dense:
        assert args.dense_connections > 0.0, 'a zero coupling switches CifCafDense off'
    extra_decoder_args = shlex.split(args.decoder_args)

    head_metas = metas(args.dense)
    if args.dense:
        cif_meta, caf_meta, dense_meta = head_metas
    else:
        (cif_meta, caf_meta), dense_meta = head_metas, None

    dec_parser = argparse.ArgumentParser()
    openpifpaf.decoder.cli(dec_parser)
    dec_argv = ['--dense-connections', repr(args.dense_connections)] if args.dense else []
    if args.force_complete_pose:
        dec_argv.append('--force-complete-pose')
    dec_argv += extra_decoder_args
    dec_args = dec_parser.parse_args(dec_argv)
    openpifpaf.decoder.configure(dec_args)
    if args.dense:
        # openpifpaf's own factories: with --dense-connections only CifCafDense answers
        assert openpifpaf.decoder.CifCaf.factory(head_metas) == []
        decoders = openpifpaf.decoder.cifcaf.CifCafDense.factory(head_metas)
    else:
        # without --dense-connections (and with two heads) only CifCaf answers
        assert openpifpaf.decoder.cifcaf.CifCafDense.factory(head_metas) == []
        decoders = openpifpaf.decoder.CifCaf.factory(head_metas)
    assert len(decoders) == 1, (decoders, dec_argv)
    decoder = decoders[0]

    steps = [transforms.NormalizeAnnotations()]
    if args.long_edge:
        steps.append(transforms.RescaleAbsolute(args.long_edge))
    steps += [transforms.CenterPadTight(16), transforms.EVAL_TRANSFORM]
    preprocess = transforms.Compose(steps)

    encoders = [encoder.Cif(cif_meta), encoder.Caf(caf_meta)]
    if args.dense:
        encoders.append(encoder.Caf(dense_meta))

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval
    coco = COCO(args.annotations)
    rng = np.random.default_rng(args.seed)
    os.makedirs(args.out, exist_ok=True)

    image_ids = sorted(coco.getImgIds(catIds=[1]))
    if args.max_images:
        image_ids = image_ids[:args.max_images]

    results = []
    times = []
    n_poses = []
    for image_id in image_ids:
        info = coco.loadImgs(image_id)[0]
        anns = copy.deepcopy(coco.loadAnns(coco.getAnnIds(imgIds=image_id, catIds=[1])))
        image = PIL.Image.open(os.path.join(args.images, info['file_name'])).convert('RGB')
        meta = {'dataset_index': 0, 'image_id': image_id, 'file_name': info['file_name']}
        image_t, anns_t, meta = preprocess(image, anns, meta)

        fields = [to_eval_layout(enc(image_t, copy.deepcopy(anns_t), meta),
                                 1 if i == 0 else 2)
                  for i, enc in enumerate(encoders)]
        if args.noise > 0.0:
            fields = [corrupt_field(f, args.noise, rng) for f in fields]
        named = dict(zip(['cif', 'caf', 'caf25'], fields))
        assert [f.shape[0] for f in fields] == [17, 19, 25][:len(fields)]
        assert all(f.shape[2:] == fields[0].shape[2:] for f in fields)

        start = time.perf_counter()
        preds = decoder([torch.from_numpy(f) for f in fields])
        times.append((time.perf_counter() - start) * 1000.0)
        n_poses.append(len(preds))

        d = os.path.join(args.out, str(image_id))
        os.makedirs(d, exist_ok=True)
        np.savez_compressed(os.path.join(d, 'fields.npz'), **named)
        with open(os.path.join(d, 'decoded.json'), 'w') as f:
            json.dump([{
                'keypoints': [round(float(v), 4) for v in p.data.reshape(-1)],
                'joint_scales': [round(float(v), 4) for v in p.joint_scales],
                'score': round(float(p.score), 6),
            } for p in preds], f)
        with open(os.path.join(d, 'meta.json'), 'w') as f:
            json.dump({
                'image_id': image_id, 'file_name': info['file_name'],
                'width_height': [info['width'], info['height']],
                'stride': cif_meta.stride,
                'offset': [float(v) for v in meta['offset']],
                'scale': [float(v) for v in meta['scale']],
                'noise': args.noise, 'seed': args.seed,
                'force_complete_pose': args.force_complete_pose,
                'dense_connections': args.dense,
                'decoder_args': extra_decoder_args,
            }, f)

        for p in (ann.inverse_transform(meta) for ann in preds):
            results.append({**p.json_data(), 'image_id': image_id})

    with open(os.path.join(args.out, 'predictions.json'), 'w') as f:
        json.dump(results, f)

    stats = [0.0] * 10
    if results:
        coco_dt = coco.loadRes(os.path.join(args.out, 'predictions.json'))
        ev = COCOeval(coco, coco_dt, iouType='keypoints')
        ev.params.imgIds = image_ids  # only the images decoded here
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        stats = [float(s) for s in ev.stats]
    with open(os.path.join(args.out, 'summary.json'), 'w') as f:
        json.dump({
            'openpifpaf': openpifpaf.__version__,
            'decoder': 'CifCafDense' if args.dense else 'CifCaf',
            'dense_coupling': args.dense_connections if args.dense else None,
            'caf25_skeleton': ([list(map(int, c)) for c in dense_meta.skeleton]
                               if args.dense else None),
            'decoder_args': extra_decoder_args,
            'images': len(times),
            'image_ids': image_ids,
            'poses_per_image': n_poses,
            'predictions': len(results),
            'coco_stats': stats,
            'coco_stats_names': ['AP', 'AP50', 'AP75', 'APm', 'APl',
                                 'AR', 'AR50', 'AR75', 'ARm', 'ARl'],
            'decoder_ms': {'median': float(np.median(times)), 'mean': float(np.mean(times)),
                           'total': float(np.sum(times))},
        }, f, indent=1)
    print(json.dumps({'AP': stats[0], 'images': len(times), 'predictions': len(results),
                      'decoder_ms_median': float(np.median(times))}))


if __name__ == '__main__':
    main()
