"""CIF and CAF encoder targets of openpifpaf 0.13.11 on coco-mini images, for the encoder parity test.

For each chosen image: its person annotations through NormalizeAnnotations and CenterPadTight(16)
(the eval preprocessing without rescale), then openpifpaf's Cif and Caf encoders with CocoKp's
head metas (base stride 16, upsample 2: stride 8; AnnRescaler with self-hidden suppression; bmin
0.1).
The images are the first ones of the annotation file with a crowd annotation, the first ones
where self-hidden suppression hides a keypoint, and the first others; every image is also
encoded after RescaleAbsolute(321) (`<image id>-321.*`), as `pifpaf encode --long-edge 321`.

Written per image:
  OUT/<image id>.npz   cif (17, 5, H, W) float32: [intensity, dx, dy, bmin, scale] and
                       caf (19, 9, H, W): [intensity, dx1, dy1, dx2, dy2, bmin1, bmin2, scale1,
                       scale2], NaN where openpifpaf has NaN, and caf25 (25, 9, H, W): the
                       dense connections (CocoKp's `--cocokp-with-dense` head: only in the
                       field of view, left out where the sparse skeleton is shorter)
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

    CocoKp.with_dense = True
    datamodule = CocoKp()
    cif_meta, caf_meta, dense_meta = (copy.deepcopy(m) for m in datamodule.head_metas)
    for m in (cif_meta, caf_meta, dense_meta):
        m.base_stride = 16
        m.upsample_stride = 2
    cif_encoder = openpifpaf.encoder.Cif(cif_meta, bmin=0.1)
    caf_encoder = openpifpaf.encoder.Caf(caf_meta, bmin=0.1)
    dense_encoder = openpifpaf.encoder.Caf(dense_meta, bmin=0.1)
    def preprocess(long_edge):
        return openpifpaf.transforms.Compose([
            openpifpaf.transforms.NormalizeAnnotations(),
        ] + ([openpifpaf.transforms.RescaleAbsolute(long_edge)] if long_edge else []) + [
            openpifpaf.transforms.CenterPadTight(16),
        ])

    os.makedirs(args.out, exist_ok=True)
    for kind, ids in kinds.items():
        for image_id, long_edge in ((i, e) for i in ids for e in (None, 321)):
            info = images[image_id]
            image = PIL.Image.new('RGB', (info['width'], info['height']))
            meta = {'image_id': image_id}
            image, anns, meta = preprocess(long_edge)(image, copy.deepcopy(anns_of[image_id]), meta)
            name = '{}-{}'.format(image_id, long_edge) if long_edge else str(image_id)
            encoded_image = openpifpaf.transforms.EVAL_TRANSFORM(image, anns, meta)[0]
            cif = cif_encoder(encoded_image, copy.deepcopy(anns), meta).numpy()
            caf = caf_encoder(encoded_image, copy.deepcopy(anns), meta).numpy()
            caf25 = dense_encoder(encoded_image, copy.deepcopy(anns), meta).numpy()
            annotations = [{
                'keypoints': a['keypoints'].tolist(),
                'bbox': a['bbox'].tolist(),
                'iscrowd': int(a['iscrowd']),
            } for a in anns]
            np.savez_compressed(os.path.join(args.out, name + '.npz'),
                                cif=cif.astype(np.float32), caf=caf.astype(np.float32),
                                caf25=caf25.astype(np.float32))
            with open(os.path.join(args.out, name + '.json'), 'w') as f:
                json.dump({
                    'kind': kind,
                    'image_id': image_id,
                    'long_edge': long_edge,
                    'annotations': annotations,
                    'size': list(image.size),
                    'valid_area': [float(v) for v in meta['valid_area']],
                }, f)
            print(kind, name, cif.shape, caf.shape, len(anns), 'annotations')


if __name__ == '__main__':
    main()
