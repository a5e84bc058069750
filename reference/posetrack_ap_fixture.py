"""PoseTrack pose-estimation AP fixtures from poseval (`poseval.evaluate -e`, its `evaluateAP`).

Extracts poseval (github leonid-pishchulin/poseval, its py3 port; from a git directory, by
default the mirror the `fetch` tool writes) into a temporary directory and runs its AP
evaluation on two sets, writing what it computes and prints to OUT (default
reference/fixtures/posetrack-ap/):

- `shared`: shared/reference/fixtures/posetrack/{gt,pred} (made by posetrack_fixture.py);
  poseval's numbers in `shared.json`.
- `derived18`: the `derived` set as PoseTrack 2018 files (OUT/derived18/{gt,pred}/,
  `derived18.json`), which poseval converts as it reads them (as openpifpaf's evaluation
  writes them), whose predictions' joints without score are whole people without scores.
- `derived`: ground truth and predictions this script derives deterministically (fixed seed)
  from that ground truth, written to OUT/derived/{gt,pred}/, poseval's numbers in
  `derived.json`. The ground truth gains an ignore region (a frame's people partly or wholly
  inside it) and a frame without people; the predictions drop people and joints, add noise
  (some joints beyond the PCKh threshold), false positives, a frame without predictions,
  head tops that the ground truth never has (AP NaN there), a joint without score (poseval's
  fallback score -9999) and scores drawn at random at two decimals (many ties).

Each JSON: {"ap", "pre", "rec": 15 joints and the total, as total_AP_metrics.json (NaN as
null); "table": the two lines poseval prints; "mot": its tracking metrics (`-t`) on the
same files, {"mota", "motp", "pre", "rec"}; "tied_scores": per joint, how many of the
ranked scores tie with one of another label, where the order of ties changes the AP}.

Ties: poseval ranks with numpy's default argsort, whose order of equal scores is not
specified. numpy 1.25+ on a CPU with AVX-512 sorts with x86-simd-sort, elsewhere with its
portable introsort (`aquicksort`). This script pins the portable one (it runs itself again
with NPY_DISABLE_CPU_FEATURES naming the AVX-512 features), which pifpaf reproduces.

  /root/.cache/pifpaf-reference/bin/python reference/posetrack_ap_fixture.py \
      [--poseval-git /work/.mirror/leonid-pishchulin+poseval/repo/.git] [--out DIR]

The reference env has what poseval imports (numpy, shapely, motmetrics, click).
"""
import argparse
import contextlib
import copy
import glob
import io
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.join(HERE, '..', '..', 'shared', 'reference', 'fixtures', 'posetrack')


def extract_poseval(git_dir, into):
    archive = subprocess.run(['git', '--git-dir', git_dir, 'archive', 'HEAD', 'poseval'],
                             check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', into], input=archive, check=True)
    sys.path.insert(0, into)


def nan_to_none(values):
    return [None if math.isnan(v) else v for v in values]


def run_poseval(gt_dir, pred_dir):
    from poseval import eval_helpers
    from poseval.evaluateAP import evaluateAP
    from poseval.evaluateTracking import evaluateTracking
    # poseval takes the sequences in glob's (the directory's) order, which decides the order of
    # equal scores across sequences; pifpaf takes them by name, and so does this
    unsorted_glob = glob.glob
    eval_helpers.glob.glob = lambda pattern: sorted(unsorted_glob(pattern))
    with contextlib.redirect_stdout(io.StringIO()):
        gt_frames, pr_frames = eval_helpers.load_data_dir(['', gt_dir + '/', pred_dir + '/'])
    eval_helpers.glob.glob = unsorted_glob
    # the scores and labels poseval ranks, to check for ties of mixed labels
    scores, labels, _, _ = eval_helpers.assignGTmulti(
        copy.deepcopy(gt_frames), copy.deepcopy(pr_frames), 0.5)
    tied = []
    for j in range(15):
        s = np.concatenate([np.ravel(scores[j][i]) for i in range(len(gt_frames))])
        lab = np.concatenate([np.ravel(labels[j][i]) for i in range(len(gt_frames))])
        n = 0
        for value in np.unique(s):
            if len(np.unique(lab[s == value])) > 1:
                n += int(np.sum(s == value))
        tied.append(n)
    out = tempfile.mkdtemp()
    with contextlib.redirect_stdout(io.StringIO()):
        ap, pre, rec = evaluateAP(gt_frames, pr_frames, out, True, False)
        header, row = eval_helpers.printTable(ap)
        mot = evaluateTracking(copy.deepcopy(gt_frames), copy.deepcopy(pr_frames), out, True, False)
    return {
        'ap': nan_to_none(ap.flatten().tolist()),
        'pre': nan_to_none(pre.flatten().tolist()),
        'rec': nan_to_none(rec.flatten().tolist()),
        'table': [header.rstrip('\n'), row.rstrip('\n')],
        'tied_scores': tied,
        'mot': {key: nan_to_none(mot[key].flatten().tolist()) for key in ('mota', 'motp', 'pre', 'rec')},
    }


def derive(gt_dir, out_dir, seed=0):
    """Ground truth and predictions derived from the ground truth in gt_dir."""
    rng = np.random.default_rng(seed)
    os.makedirs(os.path.join(out_dir, 'gt'), exist_ok=True)
    os.makedirs(os.path.join(out_dir, 'pred'), exist_ok=True)

    def tied_score(joint):
        return round(float(rng.uniform(0.05, 1.0)), 2)

    missing_score_done = False
    for si, path in enumerate(sorted(glob.glob(os.path.join(gt_dir, '*.json')))):
        name = os.path.basename(path)
        frames = json.load(open(path))['annolist']
        gt_frames, pr_frames = [], []
        for k, frame in enumerate(frames):
            frame = copy.deepcopy(frame)
            rects = frame['annorect']
            if si == 0 and k == 1:
                frame['annorect'] = []  # not labeled: poseval drops it and its predictions
            if si == 1 and k in (1, 2):
                # a region over the first person's head box and beyond, in frame 2 over
                # everybody (no ground truth left there: every prediction a false positive)
                r = rects[0]
                x1, y1 = r['x1'][0] - 40, r['y1'][0] - 40
                x2, y2 = r['x2'][0] + 40, r['y2'][0] + 120
                if k == 2:
                    x1, y1, x2, y2 = -1e4, -1e4, 1e4, 1e4
                frame['ignore_regions'] = [{'point': [
                    {'x': [x1], 'y': [y1]}, {'x': [x2], 'y': [y1]},
                    {'x': [x2], 'y': [y2]}, {'x': [x1], 'y': [y2]}]}]
            gt_frames.append(frame)

            preds = []
            if not (si == 1 and k == 4):  # a frame without predictions
                for ri, r in enumerate(rects):
                    if rng.random() < 0.15:
                        continue  # a person missed
                    head = 0.6 * math.hypot(r['x2'][0] - r['x1'][0], r['y2'][0] - r['y1'][0])
                    points = []
                    for p in r['annopoints'][0]['point']:
                        j = p['id'][0]
                        if rng.random() < 0.1:
                            continue  # a joint dropped
                        # mostly within PCKh 0.5, sometimes beyond
                        spread = 0.6 if rng.random() < 0.15 else 0.12
                        x = p['x'][0] + float(rng.normal(scale=spread * head))
                        y = p['y'][0] + float(rng.normal(scale=spread * head))
                        point = {'id': [j], 'x': [x], 'y': [y]}
                        if not (missing_score_done is False and si == 1 and k == 3 and j == 6):
                            point['score'] = [tied_score(j)]
                        else:
                            missing_score_done = True
                        points.append(point)
                    if ri % 3 == 0 and points:
                        # a head top the ground truth never has
                        top = points[0]
                        points.append({'id': [14], 'x': [top['x'][0]], 'y': [top['y'][0] - 30.0],
                                       'score': [tied_score(14)]})
                    if points:
                        preds.append({'track_id': [ri], 'score': [0.5], 'annopoints': [{'point': points}]})
                if k % 2 == 0:
                    # a false positive far from everybody
                    points = [{'id': [j], 'x': [5.0 + j], 'y': [5.0 + 2 * j], 'score': [tied_score(j)]}
                              for j in range(14)]
                    preds.append({'track_id': [900 + k], 'score': [0.1], 'annopoints': [{'point': points}]})
                # people listed in random order: matching must not depend on it
                preds = [preds[i] for i in rng.permutation(len(preds))]
            pr_frames.append({'image': frame['image'], 'annorect': preds})
        with open(os.path.join(out_dir, 'gt', name), 'w') as f:
            json.dump({'annolist': gt_frames}, f)
        with open(os.path.join(out_dir, 'pred', name), 'w') as f:
            json.dump({'annolist': pr_frames}, f)


AVX512 = 'AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR'


COCO_ORDER = ['nose', 'head_bottom', 'head_top', 'left_ear', 'right_ear', 'left_shoulder',
              'right_shoulder', 'left_elbow', 'right_elbow', 'left_wrist', 'right_wrist', 'left_hip',
              'right_hip', 'left_knee', 'right_knee', 'left_ankle', 'right_ankle']
JOINT_NAMES = ['right_ankle', 'right_knee', 'right_hip', 'left_hip', 'left_knee', 'left_ankle',
               'right_wrist', 'right_elbow', 'right_shoulder', 'left_shoulder', 'left_elbow',
               'left_wrist', 'head_bottom', 'nose', 'head_top']


def to_posetrack18(annolist_dir, out_dir):
    """The annolist files of annolist_dir as PoseTrack 2018 files (poseval converts them back
    when it reads them): sequence i's images named images/val/00000i_mpii_test/NNNNNN.jpg (a
    name poseval's conversion can parse), a person's scores [] where one of its joints has none."""
    os.makedirs(out_dir, exist_ok=True)
    for si, path in enumerate(sorted(glob.glob(os.path.join(annolist_dir, '*.json')))):
        frames = json.load(open(path))['annolist']
        images, annotations = [], []
        for k, frame in enumerate(frames):
            image_id = 10000000000 + (si + 1) * 10000 + k
            image = {'file_name': 'images/val/{:06d}_mpii_test/{:06d}.jpg'.format(si + 1, k),
                     'id': image_id, 'frame_id': image_id, 'is_labeled': bool(frame['annorect'])}
            if frame.get('ignore_regions'):
                image['ignore_regions_x'] = [[p['x'][0] for p in r['point']] for r in frame['ignore_regions']]
                image['ignore_regions_y'] = [[p['y'][0] for p in r['point']] for r in frame['ignore_regions']]
            images.append(image)
            for rect in frame['annorect']:
                keypoints, scores = [0.0] * 51, [0.0] * 17
                complete = True
                for p in rect['annopoints'][0]['point']:
                    i = COCO_ORDER.index(JOINT_NAMES[p['id'][0]])
                    keypoints[3 * i:3 * i + 3] = [p['x'][0], p['y'][0], 1]
                    if 'score' in p:
                        scores[i] = p['score'][0]
                    complete = complete and ('score' in p or 'is_visible' in p)
                ann = {'image_id': image_id, 'track_id': rect['track_id'][0], 'keypoints': keypoints,
                       'category_id': 1}
                if 'x1' in rect:
                    x1, y1 = rect['x1'][0], rect['y1'][0]
                    ann['bbox_head'] = [x1, y1, rect['x2'][0] - x1, rect['y2'][0] - y1]
                if 'score' in rect:
                    ann['score'] = rect['score'][0]
                    ann['scores'] = scores if complete else []
                annotations.append(ann)
        with open(os.path.join(out_dir, os.path.basename(path)), 'w') as f:
            json.dump({'images': images, 'annotations': annotations,
                       'categories': [{'name': 'person', 'id': 1, 'keypoints': COCO_ORDER}]}, f)


def main():
    if os.environ.get('NPY_DISABLE_CPU_FEATURES') != AVX512:
        # numpy reads it at import: run again with it
        os.environ['NPY_DISABLE_CPU_FEATURES'] = AVX512
        os.execv(sys.executable, [sys.executable] + sys.argv)
    from numpy.core._multiarray_umath import __cpu_features__
    assert not __cpu_features__.get('AVX512_SKX'), 'numpy still dispatches to AVX-512'
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--poseval-git', default='/work/.mirror/leonid-pishchulin+poseval/repo/.git')
    parser.add_argument('--shared', default=SHARED)
    parser.add_argument('--out', default=os.path.join(HERE, 'fixtures', 'posetrack-ap'))
    args = parser.parse_args()
    extract_poseval(args.poseval_git, tempfile.mkdtemp(prefix='poseval-'))
    os.makedirs(args.out, exist_ok=True)

    sets = {'shared': (os.path.join(args.shared, 'gt'), os.path.join(args.shared, 'pred'))}
    derived = os.path.join(args.out, 'derived')
    derive(os.path.join(args.shared, 'gt'), derived)
    sets['derived'] = (os.path.join(derived, 'gt'), os.path.join(derived, 'pred'))
    derived18 = os.path.join(args.out, 'derived18')
    to_posetrack18(os.path.join(derived, 'gt'), os.path.join(derived18, 'gt'))
    to_posetrack18(os.path.join(derived, 'pred'), os.path.join(derived18, 'pred'))
    sets['derived18'] = (os.path.join(derived18, 'gt'), os.path.join(derived18, 'pred'))
    for name, (gt, pred) in sets.items():
        result = run_poseval(gt, pred)
        with open(os.path.join(args.out, name + '.json'), 'w') as f:
            json.dump(result, f, indent=1)
        print(name, '\n'.join(result['table']), sep='\n')


if __name__ == '__main__':
    main()
