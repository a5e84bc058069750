"""COCO-WholeBody evaluation by openpifpaf's `WholebodyMetric`, for the wholebody eval parity test.

Makes a small ground truth in COCO-WholeBody's layout (as `coco_wholebody_val_v1.0.json` is
laid out) from the first coco-mini val images, predictions against it as openpifpaf's 133-keypoint
`Annotation.json_data()` writes them, and scores them with openpifpaf 0.13.11's own
`openpifpaf.plugins.wholebody.wholebody_metric.WholebodyMetric`, the way `openpifpaf.eval`
drives it: `WholebodyMetric(gt, max_per_image=20, category_ids=[1], iou_type='keypoints')`,
`metric.accumulate(annotations, {'image_id': ...})` once per image the eval loader yields
(real `openpifpaf.Annotation` objects), then `metric.stats()`. That runs, on pycocotools'
`COCO.loadRes` of the accumulated results, six xtcocotools `COCOeval(gt, dt, iou_type, sigmas,
use_area=True)`: `keypoints_body`, `_foot`, `_face`, `_lefthand`, `_righthand` and
`keypoints_wholebody`, and reports the last one's stats. The script records all six.

Ground truth (the first N_IMAGES images of coco-mini's person_keypoints_val2017.json, in file
order, with and without people; COCO's `keypoints`, `bbox`, `area`, `iscrowd`, `num_keypoints`,
`id` kept, `segmentation` dropped):
  * `foot_kpts` (6) near the ankles, `face_kpts` (68, the 300-W layout) around the nose,
    `lefthand_kpts` / `righthand_kpts` (21) fanned out from the wrists along the forearm, each
    part labelled only where its body anchor is and then not always (some parts left
    unlabelled: all zero, `*_valid` false, box [0, 0, 0, 0]); labelled parts have some
    keypoints at v = 1 and some unlabelled ones; `face_box` / `*hand_box` enclose the labelled
    keypoints;
  * two people with no body keypoints (`num_keypoints` 0) get a labelled part: a left hand on
    349860 (an image the eval loader yields) and a face on 117645, whose only person has no body
    keypoints, so openpifpaf's eval loader (annotation filter, `min_kp_anns` 1) skips the image
    while COCOeval, which `_stats` leaves on all ground-truth images, still counts the face;
  * COCO's crowd annotation (217285) is kept, all parts unlabelled.

Predictions (per image the eval loader yields, in its order; at most 20 per image, sorted by
score as openpifpaf's decoder returns them, so `accumulate`'s truncation keeps them all):
  * per non-crowd person with labelled keypoints: missed one time in seven, else each labelled
    keypoint with Gaussian noise of 0.05 to 2 times its OKS scale (sqrt(area) * 2 sigma, drawn
    per person and part), confidence in (0.3, 1]; unlabelled keypoints either not found
    (0, 0, 0) or guessed near the part with a low confidence; some labelled parts not found
    at all (all confidences 0: xtcocotools drops such a result from that part's evaluation);
  * the left hand of 1206737 predicted alone (no body keypoint: dropped from the body
    evaluation);
  * false positives (other images' people pasted at random places), filling the most crowded
    image to exactly 20;
  * two tied scores on the crowded image and one tie across images (COCOeval's stable
    mergesort then orders by image id, and within an image by result order);
  * no prediction at all on one image the loader yields (`NO_PREDICTION_IMAGE`): `accumulate`
    then adds its all-zero placeholder, which every part's evaluation drops again;
  * `bbox` and `score` as `Annotation.json_data()` computes them (the box from the keypoints
    with confidence > 0, widened by the joint scales; pycocotools' `loadRes` takes the result's
    `area` from that box, w * h).
  `predictions.json` is `metric.predictions` after the accumulate loop without that
  placeholder; the script asserts that scoring `predictions.json` directly (`metric._stats`)
  gives the same stats.

The script also checks that each evaluation rule the Rust side must follow changes some stat
on this fixture, by scoring a variant that breaks it: ground-truth ignore from `num_keypoints`
(pycocotools) instead of the part's own count of v > 0; results with no positive confidence in
the part kept (pycocotools) instead of dropped; the result's area from its keypoints' extent
instead of its box; face / hand OKS over the part box's area instead of the person's `area`;
only the accumulated image ids evaluated instead of every ground-truth image.

Written to OUT (default reference/fixtures/wholebody):
  ground_truth.json  the COCO-WholeBody-format ground truth
  predictions.json   the results list (133 keypoints as x, y, c; body, foot, face, left hand,
                     right hand, as openpifpaf's wholebody keypoint order)
  stats.json         {"stats": metric.stats()['stats'] (the keypoints_wholebody evaluation),
                      "text_labels": [...], "image_ids": the accumulated image ids in order,
                      "no_prediction_image_id": ..., "parts": {"body": [10 stats], "foot",
                      "face", "lefthand", "righthand", "wholebody"}, ...}

Run from the repository root with the reference environment's python (see
../shared/reference/setup.sh; it needs openpifpaf 0.13.11, pycocotools and xtcocotools):
  /root/.cache/pifpaf-reference/bin/python reference/wholebody_eval_fixture.py \\
      --annotations ../shared/data/coco-mini/annotations/person_keypoints_val2017.json
"""
import argparse
import contextlib
import copy
import importlib.metadata
import io
import json
import os
import tempfile
import warnings

import numpy as np
import openpifpaf
from openpifpaf.plugins.wholebody import constants as wb_constants
from openpifpaf.plugins.wholebody import wholebody_metric
from xtcocotools.cocoeval import COCOeval

N_IMAGES = 16
NO_PREDICTION_IMAGE = 165518
CROWDED_IMAGE = 217285
PARTS = ['body', 'foot', 'face', 'lefthand', 'righthand', 'wholebody']
# (name, ground-truth key, first index, last index + 1) in the 133 keypoints
SLICES = [('body', 'keypoints', 0, 17), ('foot', 'foot_kpts', 17, 23),
          ('face', 'face_kpts', 23, 91), ('lefthand', 'lefthand_kpts', 91, 112),
          ('righthand', 'righthand_kpts', 112, 133)]
# COCO body keypoint indices
NOSE, L_EYE, R_EYE = 0, 1, 2
L_ELBOW, R_ELBOW, L_WRIST, R_WRIST, L_ANKLE, R_ANKLE = 7, 8, 9, 10, 15, 16


def face_template():
    """68 face points (300-W order) in face-width units, nose tip (index 30) at the origin,
    y down."""
    pts = []
    for t in np.linspace(-1.0, 1.0, 17):  # jaw 0-16, right to left of the image
        a = t * 0.45 * np.pi
        pts.append([0.5 * np.sin(a), -0.15 + 0.55 * np.cos(a)])
    for x in np.linspace(-0.42, -0.1, 5):  # right brow 17-21
        pts.append([x, -0.42 - 0.05 * np.cos((x + 0.26) * 6)])
    for x in np.linspace(0.1, 0.42, 5):  # left brow 22-26
        pts.append([x, -0.42 - 0.05 * np.cos((x - 0.26) * 6)])
    for y in np.linspace(-0.3, -0.02, 4):  # nose bridge 27-30 (30 = tip)
        pts.append([0.0, y])
    for x in np.linspace(-0.12, 0.12, 5):  # nostrils 31-35
        pts.append([x, 0.06 - 0.03 * (1 - abs(x) / 0.12)])
    for cx in (-0.22, 0.22):  # eyes 36-41, 42-47
        for a in np.linspace(0, 2 * np.pi, 6, endpoint=False):
            pts.append([cx - 0.09 * np.cos(a), -0.25 - 0.035 * np.sin(a)])
    for a in np.linspace(0, 2 * np.pi, 12, endpoint=False):  # outer lip 48-59
        pts.append([-0.2 * np.cos(a), 0.24 - 0.08 * np.sin(a)])
    for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):  # inner lip 60-67
        pts.append([-0.12 * np.cos(a), 0.24 - 0.03 * np.sin(a)])
    pts = np.array(pts)
    pts -= pts[30]
    assert pts.shape == (68, 2)
    return pts


def hand_template():
    """21 hand points (wrist, thumb, index, middle, ring, pinky; 4 joints each) in hand-length
    units, wrist at the origin, fingers along +y."""
    pts = [[0.0, 0.0]]
    for angle, length in ((-0.9, 0.16), (-0.25, 0.2), (0.0, 0.21), (0.25, 0.2), (0.5, 0.16)):
        base = np.array([np.sin(angle) * 0.35, np.cos(angle) * 0.35])
        direction = np.array([np.sin(angle * 0.7), np.cos(angle * 0.7)])
        for j in range(4):
            pts.append(base + direction * length * j)
    return np.array(pts)


def rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def place(template, origin, size, angle, rng):
    pts = template @ rotation(angle).T * size + origin
    return pts + rng.normal(0, 0.02 * size, pts.shape)


def visibilities(rng, n, p_one=0.1, p_zero=0.1):
    u = rng.uniform(size=n)
    return np.where(u < p_zero, 0, np.where(u < p_zero + p_one, 1, 2))


def part_kpts(pts, v):
    out = []
    for (x, y), vis in zip(pts, v):
        out += [0.0, 0.0, 0] if vis == 0 else [round(float(x), 2), round(float(y), 2), int(vis)]
    return out


def part_box(kpts, margin):
    k = np.array(kpts, dtype=float).reshape(-1, 3)
    k = k[k[:, 2] > 0]
    if not len(k):
        return [0.0, 0.0, 0.0, 0.0]
    x0, y0 = k[:, 0].min() - margin, k[:, 1].min() - margin
    x1, y1 = k[:, 0].max() + margin, k[:, 1].max() + margin
    return [round(float(c), 2) for c in (x0, y0, x1 - x0, y1 - y0)]


def wholebody_annotation(a, rng, *, force=None):
    """COCO person `a` with synthetic foot / face / hand labels. `force` names a part to label
    even without a body anchor (a person with no body keypoints)."""
    body = np.array(a['keypoints'], dtype=float).reshape(17, 3)
    x, y, w, h = a['bbox']
    scale = np.sqrt(max(a['area'], 1.0))
    ann = {
        'id': a['id'], 'image_id': a['image_id'], 'category_id': 1, 'iscrowd': a['iscrowd'],
        'area': a['area'], 'bbox': a['bbox'], 'num_keypoints': a['num_keypoints'],
        'keypoints': a['keypoints'],
        'foot_kpts': [0.0] * 18, 'face_kpts': [0.0] * 204,
        'lefthand_kpts': [0.0] * 63, 'righthand_kpts': [0.0] * 63,
        'face_box': [0.0] * 4, 'lefthand_box': [0.0] * 4, 'righthand_box': [0.0] * 4,
        'face_valid': False, 'lefthand_valid': False, 'righthand_valid': False,
        'foot_valid': False,
    }
    if a['iscrowd']:
        return ann

    # feet: big toe, small toe, heel per foot, at the ankle
    foot = []
    for ankle in (L_ANKLE, R_ANKLE):
        if body[ankle, 2] > 0 and rng.uniform() < 0.85:
            forward = rng.choice([-1.0, 1.0])
            s = 0.12 * scale
            offsets = np.array([[0.55 * forward, 0.35], [0.35 * forward, 0.4], [-0.15 * forward, 0.25]])
            pts = body[ankle, :2] + offsets * s + rng.normal(0, 0.04 * s, (3, 2))
            v = np.minimum(visibilities(rng, 3, 0.2, 0.1), int(body[ankle, 2]) if rng.uniform() < 0.5 else 2)
            foot += part_kpts(pts, v)
        else:
            foot += [0.0] * 9
    ann['foot_kpts'] = foot
    ann['foot_valid'] = any(v > 0 for v in foot[2::3])

    # face around the nose, sized by the eyes or the person
    anchor = None
    if body[NOSE, 2] > 0 and rng.uniform() < 0.8:
        anchor = body[NOSE, :2]
        if body[L_EYE, 2] > 0 and body[R_EYE, 2] > 0:
            size = 2.3 * np.linalg.norm(body[L_EYE, :2] - body[R_EYE, :2])
        else:
            size = 0.18 * scale
        size = max(size, 4.0)
    elif force == 'face':
        size = 0.3 * w
        anchor = np.array([x + w / 2, y + 0.6 * size])
    if anchor is not None:
        pts = place(face_template(), anchor, size, rng.normal(0, 0.15), rng)
        face = part_kpts(pts, visibilities(rng, 68, 0.15, 0.05 if force is None else 0.0))
        ann['face_kpts'] = face
        ann['face_box'] = part_box(face, 0.05 * size)
        ann['face_valid'] = True

    # hands at the wrists, along the forearm
    for side, wrist, elbow in (('lefthand', L_WRIST, L_ELBOW), ('righthand', R_WRIST, R_ELBOW)):
        origin = None
        if body[wrist, 2] > 0 and rng.uniform() < 0.8:
            origin = body[wrist, :2]
            if body[elbow, 2] > 0:
                forearm = body[wrist, :2] - body[elbow, :2]
                size = max(0.55 * np.linalg.norm(forearm), 3.0)
                angle = np.arctan2(-forearm[0], forearm[1])
            else:
                size = 0.1 * scale
                angle = rng.uniform(-np.pi, np.pi)
        elif force == side:
            size = 0.4 * w
            origin = np.array([x + 0.3 * w, y + 0.3 * h])
            angle = 0.3
        if origin is not None:
            pts = place(hand_template(), origin, size, angle + rng.normal(0, 0.2), rng)
            hand = part_kpts(pts, visibilities(rng, 21, 0.1, 0.15 if force is None else 0.0))
            ann[side + '_kpts'] = hand
            ann[side + '_box'] = part_box(hand, 0.05 * size)
            ann[side + '_valid'] = any(v > 0 for v in hand[2::3])
    return ann


def ground_truth(coco, rng):
    images = coco['images'][:N_IMAGES]
    ids = [i['id'] for i in images]
    annotations = []
    for image_id in ids:
        for a in coco['annotations']:
            if a['image_id'] != image_id or a['category_id'] != 1:
                continue
            force = {1206737: 'lefthand', 426554: 'face'}.get(a['id'])
            annotations.append(wholebody_annotation(a, rng, force=force))
    category = dict(coco['categories'][0])
    assert category['id'] == 1 and category['name'] == 'person'
    return {
        'images': [{k: i[k] for k in ('id', 'file_name', 'width', 'height')} for i in images],
        'annotations': annotations,
        'categories': [category],
    }


def wholebody_133(ann):
    """The ground truth's 133 keypoints, [133, 3], in openpifpaf's wholebody order."""
    return np.concatenate([np.array(ann[key], dtype=float).reshape(-1, 3) for _, key, _, _ in SLICES])


def loader_image_ids(gt):
    """The images openpifpaf's wholebody eval loader yields: `CocoDataset` with
    `annotation_filter=True`, `min_kp_anns=1`, `category_ids=[1]` (plugins/coco/dataset.py
    `filter_for_annotations`), in the annotation file's image order."""
    out = []
    for img in gt['images']:
        anns = [a for a in gt['annotations'] if a['image_id'] == img['id'] and not a['iscrowd']]
        if any(any(v > 0 for v in a['keypoints'][2::3]) for a in anns):
            out.append(img['id'])
    return out


def new_annotation():
    return openpifpaf.Annotation(
        keypoints=wb_constants.WHOLEBODY_KEYPOINTS,
        skeleton=wb_constants.WHOLEBODY_SKELETON,
        score_weights=wb_constants.WHOLEBODY_SCORE_WEIGHTS,
    )


def predicted(gt_ann, rng, *, sigmas, offset=(0.0, 0.0)):
    """An openpifpaf Annotation for ground truth `gt_ann`, by the rules of the docstring."""
    kps = wholebody_133(gt_ann)
    scale = np.sqrt(max(gt_ann['area'], 1.0))
    x, y, w, h = gt_ann['bbox']
    data = np.zeros((133, 3))
    level = rng.uniform(0.3, 1.0)  # how sure the network is of this person
    for name, _, first, last in SLICES:
        part = kps[first:last]
        labelled = part[:, 2] > 0
        if not np.any(labelled):
            # an unlabelled part: usually not found, sometimes guessed near the person
            if rng.uniform() < 0.25:
                centre = np.array([x + w / 2, y + h / 2])
                n = last - first
                data[first:last, :2] = centre + rng.normal(0, 0.15 * scale, (n, 2))
                data[first:last, 2] = rng.uniform(0.02, 0.2, n)
            continue
        if name != 'body' and rng.uniform() < 0.15:
            continue  # a labelled part not found at all
        factor = rng.choice([0.05, 0.15, 0.4, 1.0, 2.0])
        sd = factor * scale * 2 * sigmas[first:last]
        anchor = part[labelled, :2].mean(axis=0)
        for i in range(last - first):
            if part[i, 2] > 0:
                data[first + i, :2] = part[i, :2] + rng.normal(0, sd[i], 2)
                data[first + i, 2] = min(1.0, level * rng.uniform(0.5, 1.3))
            elif rng.uniform() < 0.5:
                data[first + i, :2] = anchor + rng.normal(0, 2 * sd[i] + 1.0, 2)
                data[first + i, 2] = rng.uniform(0.02, 0.25)
    data[data[:, 2] > 0, :2] += offset
    ann = new_annotation()
    ann.data[:] = data
    ann.joint_scales[:] = np.where(data[:, 2] > 0, np.maximum(1.0, scale * np.array(sigmas)), 0.0)
    return ann


def predictions(gt, image_ids, rng):
    """{image_id: [openpifpaf.Annotation]} for the loader's images."""
    sigmas = np.array(wb_constants.WHOLEBODY_SIGMAS)
    images = {i['id']: i for i in gt['images']}
    by_image = {image_id: [] for image_id in image_ids}
    people = [a for a in gt['annotations']
              if not a['iscrowd'] and np.any(wholebody_133(a)[:, 2] > 0)]
    for a in people:
        if a['image_id'] not in by_image or a['image_id'] == NO_PREDICTION_IMAGE:
            continue
        if a['id'] == 1206737:  # the left hand alone
            ann = predicted(a, rng, sigmas=sigmas)
            ann.data[:91] = 0.0
            ann.joint_scales[:91] = 0.0
            by_image[a['image_id']].append(ann)
            continue
        if a['num_keypoints'] == 0 or rng.uniform() < 1 / 7:
            continue  # missed
        by_image[a['image_id']].append(predicted(a, rng, sigmas=sigmas))
    # false positives: other people pasted elsewhere, with lower confidences
    candidates = [i for i in image_ids if i != NO_PREDICTION_IMAGE]
    sources = [a for a in people if a['num_keypoints'] >= 5]
    for n in range(10):
        image_id = candidates[rng.randint(len(candidates))] if n < 8 else CROWDED_IMAGE
        src = sources[rng.randint(len(sources))]
        img = images[image_id]
        offset = (rng.uniform(-0.3, 0.3) * img['width'], rng.uniform(-0.3, 0.3) * img['height'])
        ann = predicted(src, rng, sigmas=sigmas, offset=offset)
        ann.data[:, 2] *= rng.uniform(0.2, 0.8)
        by_image[image_id].append(ann)
    while len(by_image[CROWDED_IMAGE]) < 20:
        src = sources[rng.randint(len(sources))]
        img = images[CROWDED_IMAGE]
        offset = (rng.uniform(-0.4, 0.4) * img['width'], rng.uniform(-0.4, 0.4) * img['height'])
        ann = predicted(src, rng, sigmas=sigmas, offset=offset)
        ann.data[:, 2] *= rng.uniform(0.1, 0.6)
        by_image[CROWDED_IMAGE].append(ann)
    assert len(by_image[CROWDED_IMAGE]) == 20
    assert not by_image[NO_PREDICTION_IMAGE]
    for image_id in by_image:
        # openpifpaf's decoders return their annotations sorted by score
        by_image[image_id] = sorted(by_image[image_id], key=lambda ann: -ann.score)
    # tied scores (as json_data rounds them): two on the crowded image, one across images
    crowded = by_image[CROWDED_IMAGE]
    crowded[2].fixed_score = round(float(crowded[1].score), 3)
    crowded[1].fixed_score = crowded[2].fixed_score
    other = by_image[image_ids[0]][0]
    other.fixed_score = round(float(crowded[0].score), 3)
    crowded[0].fixed_score = other.fixed_score
    for image_id in by_image:
        assert by_image[image_id] == sorted(by_image[image_id], key=lambda ann: -ann.score)
    return by_image


class Recording(COCOeval):
    """xtcocotools' COCOeval, remembering every instance the metric makes."""
    made = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        Recording.made.append(self)


def run_metric(gt_path, by_image, image_ids):
    """openpifpaf's eval: accumulate per image, then stats(); returns the metric, its stats and
    the six COCOeval instances."""
    Recording.made = []
    original = wholebody_metric.COCOeval
    wholebody_metric.COCOeval = Recording
    try:
        with contextlib.redirect_stdout(io.StringIO()) as log, warnings.catch_warnings():
            warnings.simplefilter('ignore')
            metric = wholebody_metric.WholebodyMetric(gt_path, max_per_image=20, category_ids=[1],
                                                      iou_type='keypoints')
            for image_id in image_ids:
                metric.accumulate(by_image[image_id], {'image_id': image_id})
            # _stats's loadRes adds area / id / segmentation / iscrowd to these dicts
            accumulated = copy.deepcopy(metric.predictions)
            stats = metric.stats()
    finally:
        wholebody_metric.COCOeval = original
    evals = {e.params.iouType.replace('keypoints_', ''): e for e in Recording.made}
    assert list(evals) == PARTS, list(evals)
    return metric, accumulated, stats, evals, log.getvalue()


def direct_stats(gt_path, results):
    """`WholebodyMetric._stats` on a results list, stats per part."""
    Recording.made = []
    original = wholebody_metric.COCOeval
    wholebody_metric.COCOeval = Recording
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter('ignore')
            metric = wholebody_metric.WholebodyMetric(gt_path, max_per_image=20, category_ids=[1],
                                                      iou_type='keypoints')
            metric._stats(copy.deepcopy(results))
    finally:
        wholebody_metric.COCOeval = original
    return {e.params.iouType.replace('keypoints_', ''): [float(s) for s in e.stats]
            for e in Recording.made}


class NumKeypointsIgnore(COCOeval):
    """Variant: ground truth ignored by `num_keypoints == 0` (pycocotools' rule)."""
    def _prepare(self):
        super()._prepare()
        for gts in self._gts.values():
            for g in gts:
                g['ignore'] = bool(g['iscrowd']) or g['num_keypoints'] == 0


def variant_stats(gt, results, *, cls=COCOeval, img_ids=None, gt_area=None):
    """The six evaluations as `_stats` runs them, on copies, with a variant's changes."""
    import pycocotools.coco
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()), \
            warnings.catch_warnings():
        warnings.simplefilter('ignore')
        path = os.path.join(tmp, 'gt.json')
        with open(path, 'w') as f:
            json.dump(gt, f)
        out = {}
        metric = wholebody_metric.WholebodyMetric(path)
        for part in PARTS:
            coco_gt = pycocotools.coco.COCO(path)
            if gt_area is not None:
                for a in coco_gt.anns.values():
                    a['area'] = gt_area(a, part)
            coco_dt = coco_gt.loadRes(copy.deepcopy(results))
            for ann in coco_dt.anns.values():
                k = ann['keypoints']
                ann['foot_kpts'], ann['face_kpts'] = k[17 * 3:23 * 3], k[23 * 3:91 * 3]
                ann['lefthand_kpts'], ann['righthand_kpts'] = k[91 * 3:112 * 3], k[112 * 3:133 * 3]
                ann['keypoints'] = k[0:17 * 3]
            coco_dt.anno_file = coco_dt.anns
            coco_gt.anno_file = coco_gt.anns
            ev = cls(coco_gt, coco_dt, 'keypoints_' + part,
                     np.array(getattr(metric, 'sigmas_' + part)), use_area=True)
            if img_ids is not None:
                ev.params.imgIds = img_ids
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
            out[part] = [float(s) for s in ev.stats]
    return out


def check_sensitivity(gt, results, parts, image_ids):
    """Asserts that each rule the Rust side must follow changes some stat here."""
    same = variant_stats(gt, results)
    assert same == parts, (same, parts)
    kept = copy.deepcopy(results)  # results with no positive confidence in a part kept
    for r in kept:
        for _, _, first, last in SLICES:
            c = r['keypoints'][3 * first + 2:3 * last:3]
            if not any(v > 0 for v in c):
                r['keypoints'][3 * first + 2:3 * last:3] = [1e-3] * (last - first)
    no_box = [{k: v for k, v in r.items() if k != 'bbox'} for r in results]

    def box_area(a, part):
        box = a.get({'face': 'face_box', 'lefthand': 'lefthand_box',
                     'righthand': 'righthand_box'}.get(part, ''), None)
        return box[2] * box[3] if box is not None and box[2] * box[3] > 0 else a['area']

    variants = {
        'ignore by num_keypoints': dict(cls=NumKeypointsIgnore),
        'zero-confidence parts kept': dict(results=kept),
        'result area from keypoints': dict(results=no_box),
        'part box area for OKS': dict(gt_area=box_area),
        'only accumulated images': dict(img_ids=image_ids),
    }
    for name, kwargs in variants.items():
        r = kwargs.pop('results', results)
        other = variant_stats(gt, r, **kwargs)
        changed = [f'{part}:{label}' for part in PARTS
                   for label, a, b in zip(wholebody_metric.WholebodyMetric.text_labels_keypoints,
                                          parts[part], other[part]) if a != b]
        assert changed, f'{name}: the fixture does not tell the rules apart'
        print(f'{name}: changes {len(changed)} stats, e.g. {", ".join(changed[:6])}')


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser()
    parser.add_argument('--annotations', required=True,
                        help='coco-mini person_keypoints_val2017.json')
    parser.add_argument('--out', default=os.path.join(here, 'fixtures', 'wholebody'))
    parser.add_argument('--seed', type=int, default=2)
    args = parser.parse_args()
    assert openpifpaf.__version__.startswith('0.13.11'), openpifpaf.__version__

    with open(args.annotations) as f:
        coco = json.load(f)
    rng = np.random.RandomState(args.seed)
    gt = ground_truth(coco, rng)
    image_ids = loader_image_ids(gt)
    assert NO_PREDICTION_IMAGE in image_ids and CROWDED_IMAGE in image_ids
    assert 117645 not in image_ids  # its face is counted, its image never accumulated
    by_image = predictions(gt, image_ids, rng)

    os.makedirs(args.out, exist_ok=True)
    gt_path = os.path.join(args.out, 'ground_truth.json')
    with open(gt_path, 'w') as f:
        json.dump(gt, f, separators=(',', ':'))

    metric, accumulated, stats, evals, log = run_metric(gt_path, by_image, image_ids)
    assert metric.sigmas_wholebody == list(wb_constants.WHOLEBODY_SIGMAS)
    parts = {part: [float(s) for s in evals[part].stats] for part in PARTS}
    assert stats['stats'] == parts['wholebody']

    # predictions.json: the accumulated results without accumulate's placeholder
    placeholder = [r for r in accumulated if r['image_id'] == NO_PREDICTION_IMAGE]
    assert len(placeholder) == 1 and placeholder[0]['score'] == 0.001
    assert not any(placeholder[0]['keypoints'])
    results = [r for r in accumulated if r['image_id'] != NO_PREDICTION_IMAGE]
    assert all(len(r['keypoints']) == 133 * 3 for r in results)
    assert all(set(r) == {'keypoints', 'bbox', 'score', 'category_id', 'image_id'} for r in results)
    dt_path = os.path.join(args.out, 'predictions.json')
    with open(dt_path, 'w') as f:
        json.dump(results, f, separators=(',', ':'))
    with open(dt_path) as f:
        assert direct_stats(gt_path, json.load(f)) == parts

    print(log[log.rindex('Evaluate annotation type *keypoints_wholebody*'):])
    check_sensitivity(gt, results, parts, image_ids)

    per_image = {str(i): len(by_image[i]) for i in image_ids}
    summary = {
        'stats': stats['stats'],
        'text_labels': stats['text_labels'],
        'image_ids': image_ids,
        'no_prediction_image_id': NO_PREDICTION_IMAGE,
        'parts': parts,
        'predictions_per_image': per_image,
        'n_ground_truth': len(gt['annotations']),
        'n_predictions': len(results),
        'openpifpaf': openpifpaf.__version__,
        'xtcocotools': importlib.metadata.version('xtcocotools'),
        'pycocotools': importlib.metadata.version('pycocotools'),
    }
    with open(os.path.join(args.out, 'stats.json'), 'w') as f:
        json.dump(summary, f, indent=1)
        f.write('\n')
    print(json.dumps({'stats': summary['stats'], 'parts': parts}))


if __name__ == '__main__':
    main()
