"""`python -m openpifpaf.eval` fixture: a small COCO keypoint set and openpifpaf's eval output on it.

The checkpoint is the detector fixture (shared/reference/fixtures/detector: a shufflenetv2k16
fitted to six coco-mini train images at long edge 321, resized as openpifpaf's Predictor does,
with Pillow). openpifpaf's eval rescales with scipy's zoom instead (RescaleAbsolute without
`fast`), and on zoomed images this over-fitted network finds nobody. So the images here are
already at long edge 321, resized as the Predictor resizes (openpifpaf's own RescaleAbsolute
with `fast=True`), and written as PNGs (the fitted network is as sensitive as that), with their annotations through the same
transform; the eval then runs with `--coco-eval-long-edge 0` (no rescale).

openpifpaf's cocokp eval always reads `data-mscoco/annotations/person_keypoints_val2017.json`
and `data-mscoco/images/val2017/` (the `--cocokp-val-*` flags do not reach its eval loader):
the script runs it in a scratch directory with those paths linked to the fixture.

Written to OUT/:
  annotations.json      the COCO keypoint file (images at long edge 321)
  images/*.png          the images
  openpifpaf.stats.json openpifpaf's OUT.stats.json
  openpifpaf.pred.json  its --eval-write-predictions output

  python eval_fixture.py --coco-mini ../../shared/data/coco-mini --checkpoint DETECTOR.pkl --out OUT [--n-images 12]
"""
import argparse
import copy
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import PIL.Image

import openpifpaf


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--coco-mini', required=True)
    parser.add_argument('--checkpoint', required=True)
    parser.add_argument('--out', required=True)
    parser.add_argument('--n-images', type=int, default=12)
    parser.add_argument('--edge', type=int, default=321)
    args = parser.parse_args()

    with open(os.path.join(args.coco_mini, 'annotations', 'person_keypoints_train2017.json')) as f:
        coco = json.load(f)
    detector_meta = os.path.join(os.path.dirname(args.checkpoint), 'meta.json')
    with open(detector_meta) as f:
        fitted = json.load(f)['ids']
    # the fitted images first, then others with people, in file order
    with_people = {a['image_id'] for a in coco['annotations']
                   if not a.get('iscrowd') and any(v > 0 for v in a['keypoints'][2::3])}
    ids = fitted + [i['id'] for i in coco['images'] if i['id'] in with_people and i['id'] not in fitted]
    ids = ids[:args.n_images]

    os.makedirs(os.path.join(args.out, 'images'), exist_ok=True)
    images, annotations = [], []
    for image_id in ids:
        info = next(i for i in coco['images'] if i['id'] == image_id)
        image = PIL.Image.open(os.path.join(args.coco_mini, 'train2017', info['file_name'])).convert('RGB')
        anns = [copy.deepcopy(a) for a in coco['annotations'] if a['image_id'] == image_id]
        # exactly the Predictor's rescale (RescaleAbsolute with fast=True, Pillow's bilinear)
        rescale = openpifpaf.transforms.Compose([
            openpifpaf.transforms.NormalizeAnnotations(),
            openpifpaf.transforms.RescaleAbsolute(args.edge, fast=True),
        ])
        image, scaled, _ = rescale(image, anns, {'dataset_index': 0, 'image_id': image_id})
        file_name = os.path.splitext(info['file_name'])[0] + '.png'
        image.save(os.path.join(args.out, 'images', file_name))
        tw, th = image.size
        images.append(dict(info, file_name=file_name, width=tw, height=th))
        for a in scaled:
            a = {k: v for k, v in a.items() if k not in ('segmentation', 'bbox_original')}
            a['keypoints'] = [round(float(v), 2) for v in np.asarray(a['keypoints']).reshape(-1)]
            a['bbox'] = [round(float(v), 2) for v in a['bbox']]
            a['area'] = round(float(a['bbox'][2] * a['bbox'][3]), 2)
            annotations.append(a)
    subset = {'images': images, 'annotations': annotations, 'categories': coco['categories']}
    with open(os.path.join(args.out, 'annotations.json'), 'w') as f:
        json.dump(subset, f)

    with tempfile.TemporaryDirectory() as scratch:
        os.makedirs(os.path.join(scratch, 'data-mscoco', 'annotations'))
        os.makedirs(os.path.join(scratch, 'data-mscoco', 'images'))
        os.symlink(os.path.abspath(os.path.join(args.out, 'annotations.json')),
                   os.path.join(scratch, 'data-mscoco', 'annotations', 'person_keypoints_val2017.json'))
        os.symlink(os.path.abspath(os.path.join(args.out, 'images')),
                   os.path.join(scratch, 'data-mscoco', 'images', 'val2017'))
        output = os.path.join(scratch, 'eval')
        subprocess.run([sys.executable, '-m', 'openpifpaf.eval', '--checkpoint', os.path.abspath(args.checkpoint),
                        '--dataset', 'cocokp', '--cocokp-upsample', '2', '--coco-eval-long-edge', '0',
                        '--loader-workers', '1', '--eval-write-predictions', '--output', output],
                       cwd=scratch, check=True)
        shutil.copy(output + '.stats.json', os.path.join(args.out, 'openpifpaf.stats.json'))
        shutil.copy(output + '.pred.json', os.path.join(args.out, 'openpifpaf.pred.json'))
    with open(os.path.join(args.out, 'openpifpaf.stats.json')) as f:
        print(json.dumps({'images': len(ids), 'stats': json.load(f)['stats']}))


if __name__ == '__main__':
    main()
