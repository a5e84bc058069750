"""TCAF encoder targets of openpifpaf 0.13.11 on frame pairs from coco-mini images, for the TCAF
encoder parity test (crates/pifpaf/tests/it/tcaf_encoder_parity.rs).

A pair is made as ../shared/reference/tracking_fixture.py makes its sequences: two same-sized
crops of one coco-mini val image, the current frame (A) shifted by (dx, dy) pixels from the
previous one (B), every person's track_id its COCO annotation id; each frame goes through
NormalizeAnnotations, an optional RescaleAbsolute, a pad (CenterPadTight(16), or CenterPad to a
larger size to leave a wide margin outside the valid area) and EVAL_TRANSFORM. Then
openpifpaf's encoder.Tcaf with PoseTrack 2018's `tcaf` head meta (base stride 16, upsample 2:
stride 8; only_in_field_of_view as Posetrack2018 sets it; bmin 0.1) is called as
transforms.pair.Encoders calls it: images [A, B], annotations [A's, B's], metas [A's, B's].

The cases:
  shifted-350679    ten people, many hidden keypoints (self-hidden suppression would hide
                    some in a single-frame encoder; the tracking rescaler does not suppress)
  rescaled-151938   RescaleAbsolute(401) and a shift up-left
  missing-350679    one person left out of frame A and another out of frame B
  nokps-183709      people without keypoints in both frames: one background-mask rectangle
                    around all of them (the tracking rescaler's union box)
  crowd-217285      a crowd, thirteen people, CenterPad to 672x480: the union box of the crowd
                    in both frames, and targets not masked outside the valid area

Written per case:
  OUT/<case>.npz    tcaf (17, 9, H, W) float32: [intensity, dx1, dy1, dx2, dy2, bmin1, bmin2,
                    scale1, scale2], joint 1 in frame A, joint 2 in frame B; NaN where
                    openpifpaf has NaN
  OUT/<case>.json   {"kind", "image_id", "shift": [dx, dy], "size": [width, height] of frame A
                    (the encoder's image), "current" / "previous": the frames' annotations as the
                    encoder receives them ([{"track_id", "keypoints": [[x, y, v] * 17],
                    "bbox": [x, y, w, h], "iscrowd": 0|1}], padded-image pixels),
                    "valid_area": [A's, B's], "valid_area_would_mask": whether openpifpaf's
                    mask_valid_area with A's valid area would change the targets (it is never
                    applied: the encoder gets the list of metas), "meta": the Tcaf settings}

Run with the reference environment's python (see ../shared/reference/setup.sh), from the
repository root:
  /root/.cache/pifpaf-reference/bin/python reference/tcaf_encoder_fixture.py \
      --coco ../shared/data/coco-mini --out reference/fixtures/tcaf-encoder
"""
import argparse
import copy
import json
import os

import numpy as np
import PIL.Image

import openpifpaf
from openpifpaf import encoder, transforms
from openpifpaf.plugins.posetrack import Posetrack2018
from openpifpaf.utils import mask_valid_area

CASES = [
    # name, image id, (dx, dy), long edge, pad (None: CenterPadTight(16)), drop (A, B)
    ('shifted-350679', 350679, (9, -5), None, None, (None, None)),
    ('rescaled-151938', 151938, (-13, -6), 401, None, (None, None)),
    ('missing-350679', 350679, (7, 4), None, None, (0, 1)),
    ('nokps-183709', 183709, (-11, 14), None, None, (None, None)),
    ('crowd-217285', 217285, (12, 8), None, (672, 480), (None, None)),
]


def frame(image, anns0, origin, size, long_edge, pad, image_id):
    ox, oy = origin
    crop = image.crop((ox, oy, ox + size[0], oy + size[1]))
    anns = copy.deepcopy(anns0)
    for a in anns:
        kps = np.array(a['keypoints'], dtype=np.float32).reshape(-1, 3)
        kps[:, 0] -= ox
        kps[:, 1] -= oy
        a['keypoints'] = kps.reshape(-1).tolist()
        a['bbox'] = [a['bbox'][0] - ox, a['bbox'][1] - oy, a['bbox'][2], a['bbox'][3]]
        a['track_id'] = a['id']
    steps = [transforms.NormalizeAnnotations()]
    if long_edge:
        steps.append(transforms.RescaleAbsolute(long_edge))
    steps.append(transforms.CenterPad(pad) if pad else transforms.CenterPadTight(16))
    steps.append(transforms.EVAL_TRANSFORM)
    return transforms.Compose(steps)(crop, anns, {'dataset_index': 0, 'image_id': image_id})


def as_json(anns):
    return [{
        'track_id': int(a['track_id']),
        'keypoints': a['keypoints'].tolist(),
        'bbox': a['bbox'].tolist(),
        'iscrowd': int(a['iscrowd']),
    } for a in anns]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--coco', required=True, help='coco-mini directory')
    parser.add_argument('--out', required=True)
    args = parser.parse_args()

    with open(os.path.join(args.coco, 'annotations', 'person_keypoints_val2017.json')) as f:
        coco = json.load(f)
    images = {i['id']: i for i in coco['images']}
    anns_of = {}
    for ann in coco['annotations']:
        anns_of.setdefault(ann['image_id'], []).append(ann)

    tcaf_meta = copy.deepcopy(next(m for m in Posetrack2018().head_metas
                                   if isinstance(m, openpifpaf.headmeta.Tcaf)))
    tcaf_meta.base_stride, tcaf_meta.upsample_stride = 16, 2
    tcaf_encoder = encoder.Tcaf(tcaf_meta, bmin=0.1)

    os.makedirs(args.out, exist_ok=True)
    for name, image_id, (dx, dy), long_edge, pad, (drop_a, drop_b) in CASES:
        info = images[image_id]
        image = PIL.Image.open(os.path.join(args.coco, 'val2017', info['file_name'])).convert('RGB')
        w, h = image.size
        size = (w - abs(dx), h - abs(dy))
        origin_b = (max(0, -dx), max(0, -dy))
        origin_a = (origin_b[0] + dx, origin_b[1] + dy)
        anns0 = sorted(anns_of[image_id], key=lambda a: a['id'])
        people = [a['id'] for a in anns0 if not a['iscrowd'] and a['num_keypoints'] >= 5]

        def without(drop):
            return [a for a in anns0 if drop is None or a['id'] != people[drop]]

        xa, anns_a, meta_a = frame(image, without(drop_a), origin_a, size, long_edge, pad, image_id)
        xb, anns_b, meta_b = frame(image, without(drop_b), origin_b, size, long_edge, pad, image_id)
        tcaf = tcaf_encoder([xa, xb], [copy.deepcopy(anns_a), copy.deepcopy(anns_b)],
                            [meta_a, meta_b]).numpy().astype(np.float32)

        masked = np.copy(tcaf)
        valid_area = tcaf_encoder.rescaler.valid_area(meta_a)
        mask_valid_area(masked[:, 0], valid_area)
        for c in range(1, masked.shape[1]):
            mask_valid_area(masked[:, c], valid_area, fill_value=np.nan)
        would_mask = not np.array_equal(masked, tcaf, equal_nan=True)

        np.savez_compressed(os.path.join(args.out, name + '.npz'), tcaf=tcaf)
        with open(os.path.join(args.out, name + '.json'), 'w') as f:
            json.dump({
                'kind': name.split('-')[0],
                'image_id': image_id,
                'shift': [dx, dy],
                'long_edge': long_edge,
                'size': [int(xa.shape[2]), int(xa.shape[1])],
                'current': as_json(anns_a),
                'previous': as_json(anns_b),
                'valid_area': [[float(v) for v in m['valid_area']] for m in (meta_a, meta_b)],
                'valid_area_would_mask': bool(would_mask),
                'meta': {
                    'openpifpaf': openpifpaf.__version__,
                    'name': tcaf_meta.name, 'dataset': tcaf_meta.dataset,
                    'stride': tcaf_meta.stride, 'n_fields': tcaf_meta.n_fields,
                    'skeleton': tcaf_meta.skeleton,
                    'only_in_field_of_view': tcaf_meta.only_in_field_of_view,
                    'min_size': tcaf_encoder.min_size, 'fixed_size': tcaf_encoder.fixed_size,
                    'aspect_ratio': tcaf_encoder.aspect_ratio, 'bmin': tcaf_encoder.bmin,
                },
            }, f)
        encoded = int(np.sum(tcaf[:, 0] == 1.0))
        print(name, tcaf.shape, 'anns', len(anns_a), len(anns_b), 'encoded cells', encoded,
              'ignored cells', int(np.sum(np.isnan(tcaf[:, 0]))), 'valid area would mask', would_mask)


if __name__ == '__main__':
    main()
