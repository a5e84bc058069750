"""Car and animal keypoint evaluation by pycocotools and openpifpaf, for the parity tests of
pifpaf's ApolloCar3D and Animal-Pose evaluation (crates/pifpaf/tests/it/apollo_animal_eval.rs).

Makes small synthetic ground truths in the COCO-style formats that openpifpaf 0.13.11's plugins
convert their datasets to, a results list against each, and scores them:

  apollo-24, apollo-66  as plugins/apollocar3d/apollo_to_coco.py writes: one category `car`
      (id 1) naming the 24 or 66 keypoints, images of ApolloCar3D's 3384 x 2710 size, cars with
      every labelled keypoint at v = 2 and the others [0, 0, 0], the box enlarged by 10 % each
      side, clipped to the image and truncated to ints, area = w * h; crowd regions
      (iscrowd 1, keypoints [], num_keypoints 0, segmentation []) with ids `<image>00<k>`.
      Some cars have three or fewer labelled keypoints, one none at all.
  animal  as plugins/animalpose/scripts/voc_to_coco.py writes: one category `animal` (id 1)
      with `keypoints: []`, visible keypoints at v = 2, boxes from `round(x) - 1`, and the
      annotation id equal to the image id (so images with several animals repeat an id).

Predictions follow openpifpaf's `--write-predictions`: category 1, coordinates rounded to two
decimals, undetected keypoints [0, 0, 0], confidences >= 0.01, scores rounded to three
decimals, a box; per ground-truth instance either none (missed) or its keypoints with noise of
a few pixels up to far beyond 10 px, plus false positives; images without any prediction get
the placeholder pose openpifpaf's COCO metric writes (zeros, bbox [0, 0, 1, 1], score 0.001).

Scored with:
  * pycocotools' `COCOeval(gt, gt.loadRes(predictions), 'keypoints')`, `catIds = [1]`,
    `maxDets = [20]`, `kpt_oks_sigmas` = the plugin's sigmas (CAR_SIGMAS_24 / _66,
    ANIMAL_SIGMAS), every image;
  * for the cars, openpifpaf's own `plugins/apollocar3d/metrics.py::MeanPixelError`, fed as
    `openpifpaf eval` feeds it: per image (sorted ids) the ground truth as `Annotation`s of
    the non-crowd category-1 annotations with a labelled keypoint (fixed_bbox = bbox),
    crowds as `AnnotationCrowd`, and the predictions as `Annotation`s -- none for an image
    whose only result is the placeholder.

Checks (asserted): pycocotools scores the files as the Rust test feeds them to pifpaf (crowd
`keypoints: []` as zeros, the animal category's empty `keypoints` left out) exactly as they
are; dropping the cars' crowd regions, or giving the animals unique annotation ids, changes
its numbers, so the fixture exercises both rules.

Written to OUT (default reference/fixtures/apollo-animal), < 300 KB:
  <case>/ground_truth.json, <case>/predictions.json   for case in apollo-24, apollo-66, animal
  stats.json  {case: {"n_keypoints", "sigmas", "coco_stats": [AP, AP50, AP75, APm, APl, AR,
               AR50, AR75, ARm, ARl] (float64, full precision),
               "pixel_error" (cars only): {"stats": [mean pixel error, scaled, detection
               rate %, scaled], "text_labels", "keypoints", "detected", "detected_scaled"}}}

Run with the reference environment's python (openpifpaf 0.13.11 and pycocotools installed):
  /root/.cache/pifpaf-reference/bin/python reference/apollo_animal_fixture.py
"""
import argparse
import contextlib
import copy
import importlib.metadata
import io
import json
import os
import tempfile

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from openpifpaf.annotation import Annotation, AnnotationCrowd
from openpifpaf.plugins.animalpose import constants as animal
from openpifpaf.plugins.apollocar3d import constants as apollo
from openpifpaf.plugins.apollocar3d.metrics import MeanPixelError

APOLLO_SIZE = (3384, 2710)


def rounded(values, digits=2):
    return [round(float(v), digits) for v in values]


def car_box(xy, size):
    """apollo_to_coco's box: the tight box enlarged by 10 % each side, clipped, ints."""
    x0, y0 = xy.min(axis=0)
    x1, y1 = xy.max(axis=0)
    w, h = x1 - x0, y1 - y0
    x_o, y_o = max(x0 - 0.1 * w, 0), max(y0 - 0.1 * h, 0)
    x_i, y_i = min(x0 + 1.1 * w, size[0]), min(y0 + 1.1 * h, size[1])
    return [int(x_o), int(y_o), int(x_i - x_o), int(y_i - y_o)]


def instance_keypoints(rng, n, n_labelled, centre, extent):
    """`n_labelled` of `n` keypoints, uniformly in the box `centre +- extent / 2`, v = 2."""
    kps = np.zeros((n, 3))
    labelled = rng.choice(n, size=n_labelled, replace=False)
    kps[labelled, 0] = centre[0] + rng.uniform(-0.5, 0.5, n_labelled) * extent[0]
    kps[labelled, 1] = centre[1] + rng.uniform(-0.5, 0.5, n_labelled) * extent[1]
    kps[labelled, :2] = np.round(kps[labelled, :2], 1)
    kps[labelled, 2] = 2
    return kps


def apollo_ground_truth(rng, keypoints, skeleton):
    n = len(keypoints)
    images, anns = [], []
    for i in range(6):
        image_id = 171206034 + 17 * i
        images.append({'coco_url': 'unknown', 'file_name': f'{image_id}.jpg', 'id': image_id,
                       'license': 1, 'date_captured': 'unknown',
                       'width': APOLLO_SIZE[0], 'height': APOLLO_SIZE[1]})
        n_cars = [3, 2, 4, 1, 2, 0][i]
        for c in range(n_cars):
            extent = rng.uniform([150, 80], [1400, 700])
            centre = rng.uniform(extent / 2, np.array(APOLLO_SIZE) - extent / 2)
            if (i, c) == (1, 1):
                n_labelled = 3  # too few for the pixel error, still a COCO ground truth
            elif (i, c) == (2, 3):
                n_labelled = 0  # num_keypoints 0: ignored by COCO, skipped by openpifpaf
            else:
                n_labelled = int(rng.integers(4, n + 1))
            kps = instance_keypoints(rng, n, n_labelled, centre, extent)
            labelled = kps[kps[:, 2] > 0, :2]
            box = car_box(labelled if len(labelled) else np.array([centre, centre + 40]),
                          APOLLO_SIZE)
            anns.append({'image_id': image_id, 'category_id': 1, 'iscrowd': 0,
                         'id': int(f'{image_id}{c + 1}'), 'area': box[2] * box[3], 'bbox': box,
                         'num_keypoints': n_labelled,
                         'keypoints': [float(v) for v in kps.reshape(-1)],
                         'segmentation': []})
        for k in range([1, 0, 2, 0, 1, 1][i]):
            box = [int(v) for v in rng.uniform([0, 0, 50, 50], [3000, 2400, 300, 300])]
            anns.append({'image_id': image_id, 'category_id': 1, 'iscrowd': 1,
                         'id': int(f'{image_id}00{k}'), 'area': box[2] * box[3], 'bbox': box,
                         'num_keypoints': 0, 'keypoints': [], 'segmentation': []})
    category = {'name': 'car', 'id': 1, 'skeleton': [list(b) for b in skeleton],
                'supercategory': 'car', 'keypoints': list(keypoints)}
    return {'info': {'url': 'https://github.com/openpifpaf/openpifpaf',
                     'description': f'synthetic ApolloCar3D-style ground truth, {n} keypoints'},
            'images': images, 'annotations': anns, 'categories': [category]}


def animal_ground_truth(rng):
    n = len(animal.ANIMAL_KEYPOINTS)
    images, anns = [], []
    for i, (w, h) in enumerate([(500, 375), (500, 333), (375, 500), (640, 480), (500, 400)]):
        image_id = [2008000123, 20080017, 99911009, 99930044, 2010003471][i]
        images.append({'coco_url': 'unknown', 'file_name': f'{image_id}.jpg', 'id': image_id,
                       'license': 1, 'date_captured': 'unknown', 'width': w, 'height': h})
        for a in range([1, 2, 1, 3, 1][i]):
            extent = rng.uniform([60, 50], [w * 0.8, h * 0.8])
            centre = rng.uniform(extent / 2, np.array([w, h]) - extent / 2)
            n_visible = 0 if (i, a) == (4, 0) else int(rng.integers(3, n + 1))
            kps = instance_keypoints(rng, n, n_visible, centre, extent)
            x0, y0 = centre - extent / 2
            box = [round(x0) - 1, round(y0) - 1, round(extent[0]), round(extent[1])]
            anns.append({'image_id': image_id, 'category_id': 1, 'iscrowd': 0,
                         'id': image_id, 'area': box[2] * box[3], 'bbox': box,
                         'num_keypoints': n_visible,
                         'keypoints': [float(v) for v in kps.reshape(-1)],
                         'segmentation': []})
    category = {'name': 'animal', 'id': 1, 'skeleton': animal.ANIMAL_SKELETON,
                'supercategory': 'animal', 'keypoints': []}
    return {'info': {'url': 'https://github.com/openpifpaf/openpifpaf',
                     'description': 'synthetic Animalpose-style ground truth'},
            'images': images, 'annotations': anns, 'categories': [category]}


def prediction(rng, kps, noise_px, image_size):
    """A result near `kps` (n x 3): labelled keypoints moved by about `noise_px`, one in four
    unlabelled ones guessed near the centre, the rest undetected [0, 0, 0]."""
    n = len(kps)
    labelled = kps[:, 2] > 0
    centre = kps[labelled, :2].mean(axis=0) if labelled.any() else np.array(image_size) / 2
    out = np.zeros((n, 3))
    for k in range(n):
        if labelled[k]:
            # a mix of offsets below and above 10 px, some exactly around the threshold
            scale = noise_px * rng.choice([0.3, 1.0, 1.0, 2.5, 6.0])
            angle = rng.uniform(0, 2 * np.pi)
            r = abs(rng.normal(scale, scale / 3))
            out[k, :2] = kps[k, :2] + r * np.array([np.cos(angle), np.sin(angle)])
            out[k, 2] = rng.uniform(0.05, 1.0)
        elif rng.uniform() < 0.25:
            out[k, :2] = centre + rng.normal(0, 30, 2)
            out[k, 2] = rng.uniform(0.01, 0.4)
    if rng.uniform() < 0.3 and labelled.sum() > 4:
        out[np.flatnonzero(labelled)[0]] = 0.0  # a labelled keypoint the decoder missed
    return pose_result(out, float(rng.uniform(0.05, 0.95)))


def pose_result(kps, score):
    visible = kps[:, 2] > 0
    kps = kps.copy()
    kps[visible, 2] = np.maximum(0.01, kps[visible, 2])
    kps = np.around(kps, 2)
    if visible.any():
        x0, y0 = kps[visible, :2].min(axis=0) - 3.0
        x1, y1 = kps[visible, :2].max(axis=0) + 3.0
        bbox = rounded([x0, y0, x1 - x0, y1 - y0])
    else:
        bbox = [0.0, 0.0, 0.0, 0.0]
    return {'category_id': 1, 'keypoints': [float(v) for v in kps.reshape(-1)],
            'bbox': bbox, 'score': max(0.001, round(score, 3))}


def random_pose(rng, n, region, n_visible, score=None):
    """`n_visible` keypoints uniformly in the box `region` ([x, y, w, h])."""
    x, y, w, h = region
    kps = np.zeros((n, 3))
    idx = rng.choice(n, size=n_visible, replace=False)
    kps[idx, 0] = x + rng.uniform(0, w, n_visible)
    kps[idx, 1] = y + rng.uniform(0, h, n_visible)
    kps[idx, 2] = rng.uniform(0.05, 0.8, n_visible)
    return pose_result(kps, float(rng.uniform(0.01, 0.5)) if score is None else score)


def predictions(rng, gt, n, noise_px):
    results = []
    sizes = {img['id']: (img['width'], img['height']) for img in gt['images']}
    for image_index, img in enumerate(gt['images']):
        image_results, crowds = [], []
        for ann in gt['annotations']:
            if ann['image_id'] != img['id']:
                continue
            if ann['iscrowd']:
                crowds.append(ann)
                continue
            kps = np.asarray(ann['keypoints']).reshape(n, 3)
            if image_index == 3 or rng.uniform() < 0.15:
                continue  # missed (image 3: no prediction at all)
            image_results.append(prediction(rng, kps, noise_px, sizes[img['id']]))
        if image_index != 3:
            for _ in range(int(rng.integers(0, 3))):
                image_results.append(random_pose(rng, n, (0, 0, *sizes[img['id']]), int(rng.integers(2, n))))
            for crowd in crowds:
                # a confident pose inside a crowd region: pycocotools ignores it
                image_results.append(random_pose(rng, n, crowd['bbox'], int(rng.integers(4, n)), 0.99))
        if not image_results:
            # openpifpaf's COCO metric: at least one annotation per image for pycocotools
            image_results.append({'category_id': 1, 'keypoints': [0.0] * (3 * n),
                                  'bbox': [0, 0, 1, 1], 'score': 0.001})
        for r in image_results:
            r['image_id'] = img['id']
        results.extend(image_results)
    return results


def coco_stats(gt, dt, sigmas):
    """pycocotools' ten keypoint stats of the results `dt` on the ground truth `gt`."""
    with tempfile.TemporaryDirectory() as tmp:
        gt_path = os.path.join(tmp, 'gt.json')
        with open(gt_path, 'w') as f:
            json.dump(gt, f)
        with contextlib.redirect_stdout(io.StringIO()):
            coco = COCO(gt_path)
            ev = COCOeval(coco, coco.loadRes(copy.deepcopy(dt)), iouType='keypoints')
            ev.params.kpt_oks_sigmas = np.asarray(sigmas)
            ev.params.catIds = [1]
            ev.params.maxDets = [20]
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
    return [float(s) for s in ev.stats]


def check_sensitivity(case, gt, dt, sigmas, stats):
    """The forms the Rust test reads score the same; the rules the fixture exercises matter."""
    n = len(sigmas)
    readable = copy.deepcopy(gt)
    for ann in readable['annotations']:
        if not ann['keypoints']:
            ann['keypoints'] = [0.0] * (3 * n)
    for category in readable['categories']:
        if not category['keypoints']:
            del category['keypoints']
    assert coco_stats(readable, dt, sigmas) == stats, f'{case}: zero-filled crowd keypoints'

    if case == 'animal':
        # voc_to_coco's annotation id is the image id: pycocotools then scores the last
        # annotation of an image once per animal on it
        unique = copy.deepcopy(gt)
        for i, ann in enumerate(unique['annotations']):
            ann['id'] = i + 1
        assert coco_stats(unique, dt, sigmas) != stats, f'{case}: repeated annotation ids'
    else:
        no_crowds = copy.deepcopy(gt)
        no_crowds['annotations'] = [a for a in gt['annotations'] if not a['iscrowd']]
        assert coco_stats(no_crowds, dt, sigmas) != stats, f'{case}: crowd regions'


def pixel_error(gt, results, keypoints, skeleton):
    """openpifpaf's MeanPixelError as `openpifpaf eval` feeds it, image by image."""
    metric = MeanPixelError()
    # its lists are class attributes, shared by every instance: start from fresh ones
    metric.errors, metric.detections = [], []
    metric.errors_scaled, metric.detections_scaled = [], []
    n = len(keypoints)
    for image_id in sorted(img['id'] for img in gt['images']):
        ground_truth = []
        for ann in gt['annotations']:
            if ann['image_id'] != image_id or ann['category_id'] != 1:
                continue
            if ann['iscrowd']:
                ground_truth.append(AnnotationCrowd(['car']).set(1, np.asarray(ann['bbox'], np.float32)))
                continue
            kps = np.asarray(ann['keypoints'], dtype=np.float32).reshape(-1, 3)
            if not np.any(kps[:, 2] > 0.0):
                continue
            ground_truth.append(Annotation(keypoints, skeleton).set(
                kps, fixed_score='', fixed_bbox=np.asarray(ann['bbox'], dtype=np.float32)))
        preds = [Annotation(keypoints, skeleton).set(
                     np.asarray(r['keypoints'], dtype=np.float32).reshape(n, 3))
                 for r in results
                 if r['image_id'] == image_id and any(r['keypoints'])]
        with contextlib.redirect_stderr(io.StringIO()):
            metric.accumulate(preds, {'image_id': image_id}, ground_truth=ground_truth)
    data = metric.stats()
    return {'stats': [float(s) for s in data['stats']], 'text_labels': data['text_labels'],
            'keypoints': len(metric.detections), 'detected': int(sum(metric.detections)),
            'detected_scaled': int(sum(metric.detections_scaled))}


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser()
    parser.add_argument('--out', default=os.path.join(here, 'fixtures', 'apollo-animal'))
    parser.add_argument('--seed', type=int, default=24)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    cases = {
        'apollo-24': (apollo.CAR_KEYPOINTS_24, apollo.CAR_SKELETON_24, apollo.CAR_SIGMAS_24),
        'apollo-66': (apollo.CAR_KEYPOINTS_66, apollo.CAR_SKELETON_66, apollo.CAR_SIGMAS_66),
        'animal': (animal.ANIMAL_KEYPOINTS, animal.ANIMAL_SKELETON, animal.ANIMAL_SIGMAS),
    }
    summary = {'versions': {p: importlib.metadata.version(p)
                            for p in ('openpifpaf', 'pycocotools', 'numpy')}}
    for case, (keypoints, skeleton, sigmas) in cases.items():
        if case == 'animal':
            gt, noise_px = animal_ground_truth(rng), 4.0
        else:
            gt, noise_px = apollo_ground_truth(rng, keypoints, skeleton), 6.0
        dt = predictions(rng, gt, len(keypoints), noise_px)
        folder = os.path.join(args.out, case)
        os.makedirs(folder, exist_ok=True)
        gt_path = os.path.join(folder, 'ground_truth.json')
        dt_path = os.path.join(folder, 'predictions.json')
        with open(gt_path, 'w') as f:
            json.dump(gt, f, separators=(',', ':'))
        with open(dt_path, 'w') as f:
            json.dump(dt, f, separators=(',', ':'))
        with open(gt_path) as f:
            gt = json.load(f)
        with open(dt_path) as f:
            dt = json.load(f)
        entry = {'n_keypoints': len(keypoints), 'sigmas': list(sigmas),
                 'coco_stats': coco_stats(gt, dt, sigmas)}
        check_sensitivity(case, gt, dt, sigmas, entry['coco_stats'])
        if case != 'animal':
            entry['pixel_error'] = pixel_error(gt, dt, keypoints, skeleton)
            assert 0 < entry['pixel_error']['detected'] < entry['pixel_error']['keypoints']
        summary[case] = entry

    with open(os.path.join(args.out, 'stats.json'), 'w') as f:
        json.dump(summary, f, indent=1)
    print(json.dumps(summary))


if __name__ == '__main__':
    main()
