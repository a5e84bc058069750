"""CIF encoder targets of openpifpaf 0.13.11 on coco-mini images, for the encoder parity test.

For each chosen image: its person annotations through NormalizeAnnotations and CenterPadTight(16)
(the eval preprocessing without rescale), then openpifpaf's Cif encoder with CocoKp's CIF head
meta (base stride 16, upsample 2: stride 8; AnnRescaler with self-hidden suppression; bmin 0.1).
The images are the first ones of the annotation file with a crowd annotation, the first ones
where self-hidden suppression hides a keypoint, and the first others.

Written per image:
  OUT/<image id>.npz   cif (17, 5, H, W) float32: [intensity, dx, dy, bmin, scale], NaN where
                       openpifpaf has NaN
  OUT/<image id>.json  {"annotations": [{"keypoints": [[x, y, v] * 17], "bbox": [x, y, w, h],
                       "iscrowd": 0|1}] in padded-image pixels, as the encoder receives them,
                       "size": [width, height] of the padded image, "valid_area": [x, y, w, h]}

Run with the reference environment's python (see ../shared/reference/setup.sh):
  REF/bin/python reference/encoder_fixture.py --annotations A.json --out reference/fixtures/encoder
"""
import argparse
import copy
import json
import os

import numpy as np
import PIL.Image

import openpifpaf
from openpifpaf.encoder.annrescaler import AnnRescaler
from openpifpaf.plugins.coco import CocoKp


def suppresses_selfhidden(anns):
    keypoint_sets = [np.asarray(a['keypoints'], dtype=np.float32).reshape(-1, 3)
                     for a in anns if not a['iscrowd']]
    if not keypoint_sets:
        return False
    before = [np.copy(k) for k in keypoint_sets]
    AnnRescaler.suppress_selfhidden_(keypoint_sets)
    return any(not np.array_equal(a, b) for a, b in zip(before, keypoint_sets))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--annotations', required=True)
    parser.add_argument('--out', required=True)
    parser.add_argument('--per-kind', type=int, default=2)
    args = parser.parse_args()

    with open(args.annotations) as f:
        coco = json.load(f)
    anns_of = {}
    for ann in coco['annotations']:
        anns_of.setdefault(ann['image_id'], []).append(ann)
    images = {image['id']: image for image in coco['images']}

    kinds = {'crowd': [], 'selfhidden': [], 'plain': []}
    for image_id in sorted(anns_of):
        anns = anns_of[image_id]
        if any(a['iscrowd'] for a in anns):
            kind = 'crowd'
        elif suppresses_selfhidden(anns):
            kind = 'selfhidden'
        else:
            kind = 'plain'
        if len(kinds[kind]) < args.per_kind:
            kinds[kind].append(image_id)

    datamodule = CocoKp()
    cif_meta = copy.deepcopy(datamodule.head_metas[0])
    cif_meta.base_stride = 16
    cif_meta.upsample_stride = 2
    encoder = openpifpaf.encoder.Cif(cif_meta, bmin=0.1)
    preprocess = openpifpaf.transforms.Compose([
        openpifpaf.transforms.NormalizeAnnotations(),
        openpifpaf.transforms.CenterPadTight(16),
    ])

    os.makedirs(args.out, exist_ok=True)
    for kind, ids in kinds.items():
        for image_id in ids:
            info = images[image_id]
            image = PIL.Image.new('RGB', (info['width'], info['height']))
            meta = {'image_id': image_id}
            image, anns, meta = preprocess(image, copy.deepcopy(anns_of[image_id]), meta)
            encoded_image = openpifpaf.transforms.EVAL_TRANSFORM(image, anns, meta)[0]
            cif = encoder(encoded_image, copy.deepcopy(anns), meta).numpy()
            annotations = [{
                'keypoints': a['keypoints'].tolist(),
                'bbox': a['bbox'].tolist(),
                'iscrowd': int(a['iscrowd']),
            } for a in anns]
            np.savez_compressed(os.path.join(args.out, '{}.npz'.format(image_id)),
                                cif=cif.astype(np.float32))
            with open(os.path.join(args.out, '{}.json'.format(image_id)), 'w') as f:
                json.dump({
                    'kind': kind,
                    'annotations': annotations,
                    'size': list(image.size),
                    'valid_area': [float(v) for v in meta['valid_area']],
                }, f)
            print(kind, image_id, cif.shape, len(anns), 'annotations')


if __name__ == '__main__':
    main()
