"""``decode`` on the decoder fixture's fields (openpifpaf 0.13.11's oracle fields of coco-mini
val images) against openpifpaf's decoded poses, with the criteria of the Rust parity test:
keypoints visible in both within 0.5 px, scores within 0.01."""

import json

import numpy as np
import pytest

import pifpaf_rs
from conftest import FIXTURES


def matches(ours, reference):
    ref = np.array(reference['keypoints'], dtype=np.float32).reshape(-1, 3)
    both = (ours.data[:, 2] > 0) & (ref[:, 2] > 0)
    distance = np.hypot(*(ours.data[both, :2] - ref[both, :2]).T)
    return abs(ours.score - reference['score']) <= 0.01 and bool(np.all(distance <= 0.5))


@pytest.mark.parametrize('case', ['val-clean', 'val-noise03', 'val-clean-complete'])
def test_decode_gives_openpifpafs_poses(case):
    images = sorted(p for p in (FIXTURES / 'decoder' / case).iterdir() if (p / 'fields.npz').exists())
    n_reference = n_ours = n_matched = 0
    for image in images:
        meta = json.loads((image / 'meta.json').read_text())
        reference = json.loads((image / 'decoded.json').read_text())
        fields = np.load(image / 'fields.npz')
        ours = pifpaf_rs.decode(fields['cif'], fields['caf'], dataset='cocokp', stride=meta['stride'],
                                force_complete_pose=meta['force_complete_pose'])
        n_matched += sum(any(matches(o, r) for o in ours) for r in reference)
        n_reference += len(reference)
        n_ours += len(ours)
    assert n_reference > 0
    assert n_matched >= 0.95 * n_reference, (n_matched, n_reference)
    assert abs(n_ours - n_reference) <= 0.05 * n_reference, (n_ours, n_reference)


def test_a_decoder_is_reusable_and_takes_options():
    image = FIXTURES / 'decoder' / 'val-clean' / '109313'
    fields = np.load(image / 'fields.npz')
    decoder = pifpaf_rs.Decoder(dataset='cocokp', stride=8, seed_threshold=0.5, connection_method='max')
    first = decoder.decode(fields['cif'], fields['caf'])
    again = decoder.decode(fields['cif'], fields['caf'])
    assert first and [a.json_data() for a in first] == [a.json_data() for a in again]
    assert all(a.keypoints[0] == 'nose' for a in first)
    # an instance threshold above every pose's score leaves none
    assert pifpaf_rs.decode(fields['cif'], fields['caf'], instance_threshold=max(a.score for a in first) + 0.01) == []


def test_fields_are_read_without_a_copy_where_they_can_be():
    image = FIXTURES / 'decoder' / 'val-clean' / '109313'
    fields = np.load(image / 'fields.npz')
    # a strided view (every other value of a larger array) decodes as its copy does
    cif = np.stack([fields['cif'], np.zeros_like(fields['cif'])], axis=-1)[..., 0]
    assert not cif.flags['C_CONTIGUOUS']
    a = [p.json_data() for p in pifpaf_rs.decode(cif, fields['caf'])]
    b = [p.json_data() for p in pifpaf_rs.decode(np.ascontiguousarray(cif), fields['caf'])]
    assert a == b and a
