"""openpifpaf 0.13.11's multi-head composite loss on fixed predictions and the encoder fixtures'
targets, for the loss parity test.

Predictions are the heads' raw training-mode outputs, `(batch, fields, components, H, W)` with
components `[spread, confidence, vectors..., scales...]`. They come from a formula both sides
compute exactly: for the flat C-order index i of the prediction array,
    u = ((i * 1103515245 + 12345) mod 2**31) / 2**31      (in float64)
    x = float32(lo[c] + u * (hi[c] - lo[c]))              (c: the component of element i)
with the ranges in RANGES below (confidence logits reach under -15, the background clamp).

Targets are the `cif` and `caf` arrays of reference/fixtures/encoder/<name>.npz, cropped to the
case's `crop` [H, W] (top-left) and stacked along the batch.

Written: OUT/<case>.json with
  sources: encoder fixture names (the batch), crop: [H, W],
  cif_weights / caf_weights: the heads' `training_weights` (null for none),
  losses: {name: value} for openpifpaf's six flat head losses
          (cocokp.cif.c, cocokp.cif.vec, cocokp.cif.scales, cocokp.caf.c, ...),
  total: MultiHeadLoss's total with lambdas 1,
  grad_cif_sum, grad_cif_abs, grad_caf_sum, grad_caf_abs: per [field][component], the sum and
  the sum of absolute values of d total / d prediction over batch and pixels.

Run with the reference environment's python (see ../shared/reference/setup.sh):
  REF/bin/python reference/loss_fixture.py --encoder reference/fixtures/encoder \
      --out reference/fixtures/loss
"""
import argparse
import copy
import json
import os

import numpy as np
import torch

from openpifpaf.network.losses import Factory
from openpifpaf.plugins.coco import CocoKp

RANGES = {
    'cif': [(-4.0, 4.0), (-20.0, 6.0), (-3.0, 3.0), (-3.0, 3.0), (-2.0, 4.0)],
    'caf': [(-4.0, 4.0), (-20.0, 6.0), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0),
            (-2.0, 4.0), (-2.0, 4.0)],
}

CASES = [
    {'case': 'single', 'sources': ['139-321'], 'crop': None, 'weights': False},
    {'case': 'batch2', 'sources': ['109313-321', '151938-321'], 'crop': None, 'weights': False},
    {'case': 'weighted', 'sources': ['139'], 'crop': [48, 64], 'weights': True},
]


def predictions(shape, ranges):
    n = int(np.prod(shape))
    i = np.arange(n, dtype=np.int64)
    u = ((i * 1103515245 + 12345) % (2 ** 31)).astype(np.float64) / float(2 ** 31)
    component = (i // (shape[3] * shape[4])) % shape[2]
    lo = np.array([r[0] for r in ranges])[component]
    hi = np.array([r[1] for r in ranges])[component]
    return (lo + u * (hi - lo)).astype(np.float32).reshape(shape)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--encoder', required=True)
    parser.add_argument('--out', required=True)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)

    for case in CASES:
        targets = {'cif': [], 'caf': []}
        for name in case['sources']:
            with np.load(os.path.join(args.encoder, name + '.npz')) as npz:
                for head in targets:
                    targets[head].append(npz[head])
        crop = case['crop'] or [min(t.shape[2] for t in targets['cif']),
                                min(t.shape[3] for t in targets['cif'])]
        targets = {head: np.stack([t[:, :, :crop[0], :crop[1]] for t in ts])
                   for head, ts in targets.items()}

        cif_meta, caf_meta = (copy.deepcopy(m) for m in CocoKp().head_metas[:2])
        cif_weights = caf_weights = None
        if case['weights']:
            cif_weights = [1.0 + k / 16.0 for k in range(cif_meta.n_fields)]
            caf_weights = [2.0 - j / 18.0 for j in range(caf_meta.n_fields)]
        cif_meta.training_weights = cif_weights
        caf_meta.training_weights = caf_weights
        loss = Factory().factory([cif_meta, caf_meta])

        x = {}
        for head, meta in (('cif', cif_meta), ('caf', caf_meta)):
            n_components = 1 + meta.n_confidences + meta.n_vectors * 2 + meta.n_scales
            shape = (targets[head].shape[0], meta.n_fields, n_components) + tuple(crop)
            x[head] = torch.from_numpy(predictions(shape, RANGES[head])).requires_grad_()
        total, flat = loss([x['cif'], x['caf']],
                           [torch.from_numpy(targets['cif']), torch.from_numpy(targets['caf'])])
        total.backward()

        out = {
            'sources': case['sources'],
            'crop': crop,
            'cif_weights': cif_weights,
            'caf_weights': caf_weights,
            'losses': {name: float(value) for name, value in zip(loss.field_names, flat)},
            'total': float(total),
        }
        for head in ('cif', 'caf'):
            grad = x[head].grad.numpy().astype(np.float64)
            out['grad_{}_sum'.format(head)] = grad.sum(axis=(0, 3, 4)).tolist()
            out['grad_{}_abs'.format(head)] = np.abs(grad).sum(axis=(0, 3, 4)).tolist()
        with open(os.path.join(args.out, case['case'] + '.json'), 'w') as f:
            json.dump(out, f)
        print(case['case'], crop, out['losses'], out['total'])


if __name__ == '__main__':
    main()
