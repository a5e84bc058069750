"""Dump openpifpaf 0.13.11's pose head metas as golden values for pifpaf's metadata.

Writes ``reference/fixtures/metas.json``: one entry per pifpaf ``Dataset`` (keyed by
``Dataset::name()``), each built the way openpifpaf's own data module builds it (``CocoKp``,
``CrowdPose``, ``Posetrack2018``, ``ApolloKp`` with and without ``--apollo-use-24-kps``,
``AnimalKp``, ``Wholebody``), not read from the constants files directly. Per entry:

- ``dataset``: the dataset string the head metas carry (``Cif.dataset``);
- ``keypoints``, ``sigmas``, ``pose``, ``draw_skeleton``, ``score_weights`` of the CIF meta
  (``score_weights`` is ``null`` where the data module passes none: openpifpaf's
  ``Annotation`` then weighs every keypoint 1);
- ``skeleton``: the CAF meta's skeleton, 1-based as openpifpaf keeps it;
- ``dense_connections``: the dense CAF meta's skeleton (1-based) where the data module has one
  (``--cocokp-with-dense``, ``--posetrack-with-dense``), else ``null``;
- ``hflip``: the flip dictionary the data module hands to ``transforms.HFlip``, verbatim (it may
  name keypoints the dataset lacks: CrowdPose and PoseTrack reuse COCO's);
- ``hflip_indices``: the keypoint permutation ``transforms.HFlip`` applies, 0-based;
- ``categories``: the categories the data module evaluates with, for information.

The ``wholebody`` entry has two more keys:

- ``local_centrality_weights``: ``constants.training_weights_local_centrality``, the CIF
  training weights ``--wholebody-apply-local-centrality-weights`` selects (the CAF weights
  are derived from them per bone, as ``Wholebody.__init__`` does);
- ``eval``: the ``Wholebody`` class attributes that set its data and evaluation
  (``annotations``, ``image_dir`` and ``long_edge`` are ``eval_annotations``,
  ``eval_image_dir`` and ``eval_long_edge``; ``train_annotations``, ``train_image_dir``,
  ``square_edge``, ``bmin``, ``min_kp_anns``, ``upsample_stride`` under their own names).

The script asserts that the CIF and CAF metas of a dataset agree on keypoints, sigmas and pose.

Run from the repository root with the reference environment's Python:

    /root/.cache/pifpaf-reference/bin/python reference/metas_fixture.py

It needs only ``openpifpaf==0.13.11`` (no data, no network).
"""

import argparse
import json
import pathlib

import numpy as np
import openpifpaf
from openpifpaf.plugins import animalpose, apollocar3d, coco, crowdpose, posetrack, wholebody
from openpifpaf.transforms.hflip import _HorizontalSwap

OUT = pathlib.Path(__file__).resolve().parent / 'fixtures' / 'metas.json'


def one_based(skeleton):
    return None if skeleton is None else [[int(a), int(b)] for a, b in skeleton]


def floats(values):
    return None if values is None else [float(v) for v in values]


def hflip_indices(keypoints, hflip):
    swap = _HorizontalSwap(keypoints, dict(hflip))
    # row i holds index i before the swap; after it, row j holds the index flipped onto j
    swapped = swap(np.arange(len(keypoints), dtype=float).reshape(-1, 1))
    flip = [0] * len(keypoints)
    for target_i, source_i in enumerate(swapped[:, 0]):
        flip[int(source_i)] = target_i
    return flip


def entry(head_metas, hflip, categories):
    cif = next(m for m in head_metas if m.name == 'cif')
    caf = next(m for m in head_metas if m.name == 'caf')
    dense = [m for m in head_metas if m.name in ('caf25', 'dcaf')]
    assert cif.dataset == caf.dataset
    assert list(cif.keypoints) == list(caf.keypoints)
    assert list(cif.sigmas) == list(caf.sigmas)
    assert np.array_equal(np.asarray(cif.pose), np.asarray(caf.pose))
    pose = np.asarray(cif.pose, dtype=float)
    assert not np.any(np.isnan(pose))
    return {
        'dataset': cif.dataset,
        'keypoints': list(cif.keypoints),
        'skeleton': one_based(caf.skeleton),
        'sigmas': floats(cif.sigmas),
        'score_weights': floats(cif.score_weights),
        'hflip': dict(hflip),
        'hflip_indices': hflip_indices(list(cif.keypoints), hflip),
        'pose': pose.tolist(),
        'draw_skeleton': one_based(cif.draw_skeleton),
        'dense_connections': one_based(dense[0].skeleton) if dense else None,
        'categories': list(categories),
    }


def with_dense(module_class):
    module_class.with_dense = True
    try:
        return module_class().head_metas
    finally:
        module_class.with_dense = False


def apollo(n_keypoints):
    parser = argparse.ArgumentParser()
    apollocar3d.apollo_kp.ApolloKp.cli(parser)
    args = parser.parse_args(['--apollo-use-24-kps'] if n_keypoints == 24 else [])
    args.debug = False
    args.pin_memory = False
    apollocar3d.apollo_kp.ApolloKp.configure(args)
    module = apollocar3d.apollo_kp.ApolloKp()
    assert len(module.head_metas[0].keypoints) == n_keypoints
    return entry(module.head_metas, module.hflip, module.car_categories)


def wholebody_entry():
    module_class = wholebody.wholebody.Wholebody
    constants = wholebody.constants
    assert module_class.weights is None
    meta = entry(module_class().head_metas, constants.HFLIP, ['person'])
    meta['local_centrality_weights'] = floats(constants.training_weights_local_centrality)
    assert len(meta['local_centrality_weights']) == len(meta['keypoints'])
    meta['eval'] = {
        'annotations': module_class.eval_annotations,
        'image_dir': module_class.eval_image_dir,
        'long_edge': module_class.eval_long_edge,
        'train_annotations': module_class.train_annotations,
        'train_image_dir': module_class.train_image_dir,
        'square_edge': module_class.square_edge,
        'bmin': module_class.bmin,
        'min_kp_anns': module_class.min_kp_anns,
        'upsample_stride': module_class.upsample_stride,
    }
    return meta


def main():
    assert openpifpaf.__version__.startswith('0.13.11'), openpifpaf.__version__
    metas = {
        'cocokp': entry(with_dense(coco.CocoKp), coco.constants.HFLIP, ['person']),
        'crowdpose': entry(crowdpose.CrowdPose().head_metas,
                           crowdpose.module.HFLIP, ['person']),
        # Posetrack2018._preprocess flips with COCO's HFLIP
        'posetrack2018': entry(with_dense(posetrack.Posetrack2018),
                               coco.constants.HFLIP, ['person']),
        'apollo-24': apollo(24),
        'apollo-66': apollo(66),
        'animal': entry(animalpose.AnimalKp().head_metas, animalpose.constants.HFLIP,
                        animalpose.constants.ANIMAL_CATEGORIES),
        'wholebody': wholebody_entry(),
    }

    OUT.parent.mkdir(parents=True, exist_ok=True)
    lines = ['{']
    for d_i, (name, meta) in enumerate(metas.items()):
        lines.append(f'  {json.dumps(name)}: {{')
        for f_i, (key, value) in enumerate(meta.items()):
            comma = ',' if f_i < len(meta) - 1 else ''
            lines.append(f'    {json.dumps(key)}: {json.dumps(value, allow_nan=False)}{comma}')
        lines.append('  },' if d_i < len(metas) - 1 else '  }')
    lines.append('}')
    OUT.write_text('\n'.join(lines) + '\n')
    print(f'wrote {OUT}: {", ".join(metas)}')


if __name__ == '__main__':
    main()
