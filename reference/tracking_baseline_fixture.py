"""Pose-similarity tracking fixtures from the reference implementation (openpifpaf 0.13.11).

Runs openpifpaf's `PoseSimilarity` decoder (the Hungarian baseline of the paper's Table V)
with each of its distances `euclidean`, `euclidean4` and `oks` over the CIF and CAF fields of
the sequences made by shared/reference/tracking_fixture.py, frame by frame, online. Two
variants per sequence: every frame, and every frame with one frame's fields replaced by zeros
(no poses there, so tracks skip a frame and the skipped-frame rules of the distances apply).

Written to OUT/<sequence>/<distance>[-gap<k>].json: one list per frame of
  [{"track_id": id, "keypoints": [x, y, c] * 17, "score": s}]
in field-input pixels, as tracking_fixture.py writes `tracked.json`.

  python tracking_baseline_fixture.py SEQUENCE_DIR... --out OUT [--gap 3]
"""
import argparse
import copy
import json
import os

import numpy as np
import torch

import openpifpaf
from openpifpaf.plugins.posetrack import Posetrack2018

DISTANCES = ('euclidean', 'euclidean4', 'oks')


DECODER_PARSER = argparse.ArgumentParser()
openpifpaf.decoder.cli(DECODER_PARSER)  # once: it asserts the class defaults


def decoder_for(distance):
    openpifpaf.decoder.configure(DECODER_PARSER.parse_args(['--posesimilarity-distance', distance]))
    metas = [copy.deepcopy(m) for m in Posetrack2018().head_metas]
    by_type = {type(m).__name__: m for m in metas}
    cif_meta, caf_meta = by_type['TSingleImageCif'], by_type['TSingleImageCaf']
    for i, m in enumerate((cif_meta, caf_meta)):
        m.base_stride, m.upsample_stride, m.head_index = 16, 2, i
    return openpifpaf.decoder.PoseSimilarity(cif_meta, caf_meta)


def run(frames, distance):
    decoder = decoder_for(distance)
    out = []
    for cif, caf in frames:
        preds = decoder([torch.from_numpy(cif), torch.from_numpy(caf)])
        out.append([{'track_id': int(getattr(p, 'id_', -1)),
                     'keypoints': [round(float(v), 4) for v in p.data.reshape(-1)],
                     'score': round(float(p.score), 6)} for p in preds])
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('sequences', nargs='+')
    parser.add_argument('--out', required=True)
    parser.add_argument('--gap', type=int, default=3, help='frame whose fields become zeros')
    args = parser.parse_args()

    for sequence in args.sequences:
        name = os.path.basename(os.path.normpath(sequence))
        with open(os.path.join(sequence, 'meta.json')) as f:
            n = json.load(f)['frames']
        frames = []
        for k in range(n):
            fields = np.load(os.path.join(sequence, f'frame{k}', 'fields.npz'))
            frames.append((fields['cif'], fields['caf']))
        gapped = [(np.zeros_like(c), np.zeros_like(a)) if k == args.gap else (c, a)
                  for k, (c, a) in enumerate(frames)]

        os.makedirs(os.path.join(args.out, name), exist_ok=True)
        for distance in DISTANCES:
            for suffix, sequence_frames in (('', frames), (f'-gap{args.gap}', gapped)):
                tracked = run(sequence_frames, distance)
                path = os.path.join(args.out, name, f'{distance}{suffix}.json')
                with open(path, 'w') as f:
                    json.dump(tracked, f)
                print(path, [len(t) for t in tracked], [[p['track_id'] for p in t] for t in tracked])


if __name__ == '__main__':
    main()
