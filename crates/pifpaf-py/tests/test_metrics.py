"""The metrics against openpifpaf's numbers on the repository's fixtures: COCO (openpifpaf's
``eval`` of the detector fixture), CrowdPose and COCO-WholeBody."""

import json

import pytest

import pifpaf_rs
from conftest import ROOT

FIXTURES = ROOT / 'reference' / 'fixtures'


def read(path):
    return json.loads(path.read_text())


def test_eval_coco_gives_openpifpafs_numbers():
    directory = FIXTURES / 'eval'
    predictions = read(directory / 'openpifpaf.pred.json')
    reference = read(directory / 'openpifpaf.stats.json')
    image_ids = sorted({p['image_id'] for p in predictions})
    for given in (predictions, directory / 'openpifpaf.pred.json'):
        ours = pifpaf_rs.eval_coco(directory / 'annotations.json', given, image_ids=image_ids)
        assert list(ours) == ['AP', 'AP50', 'AP75', 'APm', 'APl', 'AR', 'AR50', 'AR75', 'ARm', 'ARl']
        assert list(ours.values()) == pytest.approx(reference['stats'], abs=1e-9)


def test_eval_crowdpose_gives_openpifpafs_numbers():
    directory = FIXTURES / 'crowdpose'
    ours = pifpaf_rs.eval_crowdpose(directory / 'ground_truth.json', directory / 'predictions.json')
    reference = read(directory / 'stats.json')
    assert list(ours) == reference['names']
    assert list(ours.values()) == pytest.approx(reference['stats'], abs=1e-9)


def test_eval_wholebody_gives_openpifpafs_numbers():
    directory = FIXTURES / 'wholebody'
    ours = pifpaf_rs.eval_wholebody(directory / 'ground_truth.json', directory / 'predictions.json')
    assert list(ours.values()) == pytest.approx(read(directory / 'stats.json')['stats'], abs=1e-9)
