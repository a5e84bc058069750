"""CrowdPose keypoint evaluation by xtcocotools, for the CrowdPose evaluation parity test.

Makes a small ground truth in CrowdPose's format from the real coco-mini val people, a set of
predictions against it, and scores them with xtcocotools'
`COCOeval(gt, dt, 'keypoints_crowd', sigmas, use_area=use_area)`, which reproduces CrowdPose's
released `crowdposetools`.

Ground truth (every coco-mini val image with a person, and a few without):
  * COCO's 17 keypoints re-labelled to CrowdPose's 14: the 12 body joints (shoulders to
    ankles) are copied; `head` is the mean of the labelled (v > 0) face keypoints (nose, eyes,
    ears), v = 2 if any of them is 2, else 1, unlabelled when none is; `neck` is the midpoint of
    the shoulders when both are labelled, v = the smaller of their two v's, else unlabelled.
  * `num_keypoints` = the number of v == 2 keypoints, as CrowdPose counts. Every eighth person
    with labelled keypoints has its v = 2 turned to 1, so it is labelled but counts zero (the
    `keypoints_crowd` ignore rule reads the field, not a count of v > 0).
  * COCO's `iscrowd` annotation is kept; COCO's `area` is kept on every other annotation, so a
    reader that used it instead of 0.53 * w * h (use_area=False) would score differently.
  * `crowdIndex` cycles through values that put images in all three groups of the released
    code (< 0.2 easy, < 0.8 medium, else hard), the boundaries 0.2 and 0.8 included.

Predictions:
  * per non-crowd person with labelled keypoints: dropped one time in seven, else its keypoints
    with Gaussian noise of 0.1 to 1.2 times the OKS scale, unlabelled ones guessed near
    the box centre, confidences in (0.05, 1], a random score (two scores tied on purpose);
  * false positives (random poses), including more than 20 poses on the most crowded image;
  * poses whose keypoints all have confidence <= 0 (some exactly on a ground truth, with a
    high score: xtcocotools drops them, pycocotools would count them), and one with a single
    positive confidence (kept);
  * with and without `bbox` (the first without: xtcocotools' `loadRes` takes its branch from
    the first result, and a first with a box would make it fail on the ones without).

Written to OUT (default reference/fixtures/crowdpose):
  ground_truth.json  the CrowdPose-format ground truth
  predictions.json   the results list
  stats.json         {"names": [AP, AP50, AP75, AR, AR50, AR75, APeasy, APmedium, APhard],
                      "stats": [...] (float64, full precision; the group APs are xtcocotools'
                      own 4-decimal rounding), "sigmas": [...], "groups": {...}}

Run with the reference environment's python (see ../shared/reference/setup.sh), which has
xtcocotools, or any python with `pip install xtcocotools numpy`:
  REF/bin/python reference/crowdpose_fixture.py \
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

import numpy as np
from xtcocotools.coco import COCO
from xtcocotools.cocoeval import COCOeval

# CrowdPose's sigmas as pifpaf's metadata (and mmpose's dataset config) spell them. The
# released crowdposetools writes `np.array([.79, ..., 1.07, ...]) / 10.0`, which differs from
# 0.107 in the last bit; the script checks that this changes no stat here.
SIGMAS = [0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089,
          0.079, 0.079]
RELEASED_SIGMAS = np.array([.79, .79, .72, .72, .62, .62, 1.07, 1.07, .87, .87, .89, .89,
                            .79, .79]) / 10.0
NAMES = ['AP', 'AP50', 'AP75', 'AR', 'AR50', 'AR75', 'APeasy', 'APmedium', 'APhard']
KEYPOINTS = ['left_shoulder', 'right_shoulder', 'left_elbow', 'right_elbow', 'left_wrist',
             'right_wrist', 'left_hip', 'right_hip', 'left_knee', 'right_knee', 'left_ankle',
             'right_ankle', 'head', 'neck']
SKELETON = [[13, 14], [14, 1], [14, 2], [1, 2], [7, 8], [1, 3], [3, 5], [2, 4], [4, 6], [1, 7],
            [2, 8], [7, 9], [9, 11], [8, 10], [10, 12]]
CROWD_INDICES = [0.05, 0.5, 0.9, 0.2, 0.8, 0.15, 0.35, 0.95, 0.0, 0.79, 0.19, 1.0]


def crowdpose_keypoints(coco_keypoints):
    """COCO's 17 [x, y, v] to CrowdPose's 14, by the rule of the module docstring."""
    k = np.asarray(coco_keypoints, dtype=np.float64).reshape(17, 3)
    out = [list(p) for p in k[5:17]]
    face = k[0:5]
    labelled = face[face[:, 2] > 0]
    if len(labelled):
        v = 2.0 if np.any(labelled[:, 2] == 2) else 1.0
        out.append([round(float(labelled[:, 0].mean()), 2), round(float(labelled[:, 1].mean()), 2), v])
    else:
        out.append([0.0, 0.0, 0.0])
    ls, rs = k[5], k[6]
    if ls[2] > 0 and rs[2] > 0:
        out.append([round((ls[0] + rs[0]) / 2, 2), round((ls[1] + rs[1]) / 2, 2), min(ls[2], rs[2])])
    else:
        out.append([0.0, 0.0, 0.0])
    flat = [float(x) for p in out for x in p]
    return [int(x) if x == int(x) else x for x in flat]


def ground_truth(coco):
    people = [a for a in coco['annotations'] if a['category_id'] == 1]
    with_people = sorted({a['image_id'] for a in people})
    without = sorted({i['id'] for i in coco['images']} - set(with_people))[:4]
    keep = set(with_people) | set(without)
    images = []
    for n, img in enumerate(sorted((i for i in coco['images'] if i['id'] in keep), key=lambda i: i['id'])):
        images.append({'id': img['id'], 'file_name': img['file_name'], 'width': img['width'],
                       'height': img['height'], 'crowdIndex': CROWD_INDICES[n % len(CROWD_INDICES)]})
    annotations = []
    n_labelled = 0
    for n, a in enumerate(sorted(people, key=lambda a: a['id'])):
        kps = crowdpose_keypoints(a['keypoints'])
        if any(v > 0 for v in kps[2::3]) and not a['iscrowd']:
            n_labelled += 1
            if n_labelled % 8 == 0:
                kps[2::3] = [1 if v == 2 else v for v in kps[2::3]]
        ann = {'id': a['id'], 'image_id': a['image_id'], 'category_id': 1, 'iscrowd': a['iscrowd'],
               'bbox': a['bbox'], 'keypoints': kps, 'num_keypoints': sum(v == 2 for v in kps[2::3])}
        if n % 2 == 0:
            ann['area'] = a['area']
        annotations.append(ann)
    category = {'id': 1, 'name': 'person', 'supercategory': 'person', 'keypoints': KEYPOINTS,
                'skeleton': SKELETON}
    return {'images': images, 'annotations': annotations, 'categories': [category]}


def rounded(values):
    return [round(float(v), 2) for v in values]


def random_pose(rng, img, n=14):
    cx, cy = rng.uniform(0, img['width']), rng.uniform(0, img['height'])
    s = rng.uniform(20, 150)
    kps = []
    for _ in range(n):
        kps += rounded([cx + rng.normal(0, s), cy + rng.normal(0, s)]) + [round(float(rng.uniform(0.05, 1)), 3)]
    return kps


def box_of(kps):
    x, y = np.array(kps[0::3]), np.array(kps[1::3])
    return rounded([x.min(), y.min(), x.max() - x.min(), y.max() - y.min()])


def predictions(gt, rng):
    images = {i['id']: i for i in gt['images']}
    results = []
    sig = np.array(SIGMAS)
    for a in gt['annotations']:
        kps = np.array(a['keypoints'], dtype=np.float64).reshape(14, 3)
        if a['iscrowd'] or not np.any(kps[:, 2] > 0) or rng.uniform() < 1 / 7:
            continue
        x, y, w, h = a['bbox']
        scale = np.sqrt(0.53 * w * h) * 2 * sig * rng.uniform(0.1, 1.2)
        out = []
        for (kx, ky, v), s in zip(kps, scale):
            if v == 0:
                kx, ky = x + w / 2 + rng.normal(0, w / 4), y + h / 2 + rng.normal(0, h / 4)
                conf = rng.uniform(0.05, 0.3)
            else:
                kx, ky = kx + rng.normal(0, s), ky + rng.normal(0, s)
                conf = rng.uniform(0.3, 1.0)
            out += rounded([kx, ky]) + [round(float(conf), 3)]
        results.append({'image_id': a['image_id'], 'category_id': 1, 'keypoints': out,
                        'score': round(float(rng.uniform(0.1, 1.0)), 4)})
    # false positives on random images, and more than maxDets = 20 on the most crowded one
    ids = sorted(images)
    for _ in range(25):
        img = images[ids[rng.randint(len(ids))]]
        results.append({'image_id': img['id'], 'category_id': 1, 'keypoints': random_pose(rng, img),
                        'score': round(float(rng.uniform(0.0, 0.6)), 4)})
    counts = {}
    for a in gt['annotations']:
        counts[a['image_id']] = counts.get(a['image_id'], 0) + 1
    crowded = max(counts, key=counts.get)
    for _ in range(12):
        results.append({'image_id': crowded, 'category_id': 1, 'keypoints': random_pose(rng, images[crowded]),
                        'score': round(float(rng.uniform(0.05, 0.95)), 4)})
    # poses with no positive confidence, some exactly on a ground truth with a high score
    scorable = [a for a in gt['annotations'] if not a['iscrowd'] and a['num_keypoints'] > 3]
    for a in scorable[:6]:
        kps = list(map(float, a['keypoints']))
        kps[2::3] = [0.0] * 14 if a['id'] % 2 else [-0.5 if i % 3 else 0.0 for i in range(14)]
        results.append({'image_id': a['image_id'], 'category_id': 1, 'keypoints': kps, 'score': 0.99})
    # ... and one with a single positive confidence, which is kept
    a = scorable[6]
    kps = list(map(float, a['keypoints']))
    kps[2::3] = [0.0] * 13 + [0.5]
    results.append({'image_id': a['image_id'], 'category_id': 1, 'keypoints': kps, 'score': 0.98})
    order = rng.permutation(len(results))
    results = [results[i] for i in order]
    # two tied scores on the same image
    same = [r for r in results if r['image_id'] == crowded]
    same[1]['score'] = same[0]['score']
    # boxes on every third result, never the first
    for n, r in enumerate(results):
        if n % 3 == 2:
            r['bbox'] = box_of(r['keypoints'])
    return results


def evaluate(gt_path, dt_path, sigmas, use_area=False):
    with contextlib.redirect_stdout(io.StringIO()) as log:
        coco_gt = COCO(gt_path)
        coco_dt = coco_gt.loadRes(dt_path)
        ev = COCOeval(coco_gt, coco_dt, 'keypoints_crowd', sigmas, use_area=use_area)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return [float(s) for s in ev.stats], log.getvalue()


def check_sensitivity(coco, gt, dt, stats):
    """Asserts that each rule the test is to check changes the stats on this fixture: the
    other rule, applied to a copy of the data, gives other numbers."""
    coco_area = {a['id']: a['area'] for a in coco['annotations']}
    labelled = copy.deepcopy(gt)  # num_keypoints as the count of v > 0 (keypoints mode)
    for a in labelled['annotations']:
        a['num_keypoints'] = sum(v > 0 for v in a['keypoints'][2::3])
    confident = copy.deepcopy(dt)  # poses with no positive confidence kept
    for r in confident:
        if not any(c > 0 for c in r['keypoints'][2::3]):
            r['keypoints'][2::3] = [1.0] * 14
    with_area = copy.deepcopy(gt)  # COCO's area (use_area=True)
    for a in with_area['annotations']:
        a['area'] = coco_area[a['id']]
    paper = copy.deepcopy(gt)  # the paper's easy group, crowdIndex < 0.1
    for img in paper['images']:
        if 0.1 <= img['crowdIndex'] < 0.2:
            img['crowdIndex'] = 0.3
    variants = {"the paper's 0.1": (paper, dt, False),
                'num_keypoints as a count': (labelled, dt, False),
                'zero-confidence poses kept': (gt, confident, False),
                "COCO's area": (with_area, dt, True)}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (g, d, use_area) in variants.items():
            gt_path, dt_path = os.path.join(tmp, 'gt.json'), os.path.join(tmp, 'dt.json')
            with open(gt_path, 'w') as f:
                json.dump(g, f)
            with open(dt_path, 'w') as f:
                json.dump(d, f)
            other, _ = evaluate(gt_path, dt_path, np.array(SIGMAS), use_area)
            changed = [n for n, a, b in zip(NAMES, stats, other) if a != b]
            assert changed, f'{name}: the fixture does not tell the rules apart'
            print(f'{name}: changes {", ".join(changed)}')


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser()
    parser.add_argument('--annotations', required=True, help='coco-mini person_keypoints_val2017.json')
    parser.add_argument('--out', default=os.path.join(here, 'fixtures', 'crowdpose'))
    parser.add_argument('--seed', type=int, default=7)
    args = parser.parse_args()

    with open(args.annotations) as f:
        coco = json.load(f)
    gt = ground_truth(coco)
    dt = predictions(gt, np.random.RandomState(args.seed))

    os.makedirs(args.out, exist_ok=True)
    gt_path = os.path.join(args.out, 'ground_truth.json')
    dt_path = os.path.join(args.out, 'predictions.json')
    with open(gt_path, 'w') as f:
        json.dump(gt, f, separators=(',', ':'))
    with open(dt_path, 'w') as f:
        json.dump(dt, f, separators=(',', ':'))

    stats, log = evaluate(gt_path, dt_path, np.array(SIGMAS))
    released, _ = evaluate(gt_path, dt_path, RELEASED_SIGMAS)
    assert stats == released, (stats, released)
    print(log[log.index(' Average Precision'):])
    check_sensitivity(coco, gt, dt, stats)

    groups = {'easy': 0, 'medium': 0, 'hard': 0}
    for img in gt['images']:
        c = img['crowdIndex']
        groups['easy' if c < 0.2 else 'medium' if c < 0.8 else 'hard'] += 1
    summary = {
        'names': NAMES,
        'stats': stats,
        'sigmas': SIGMAS,
        'groups': groups,
        'xtcocotools': importlib.metadata.version('xtcocotools'),
        'n_ground_truth': len(gt['annotations']),
        'n_predictions': len(dt),
    }
    with open(os.path.join(args.out, 'stats.json'), 'w') as f:
        json.dump(summary, f, indent=1)
        f.write('\n')
    print(json.dumps(summary))


if __name__ == '__main__':
    main()
