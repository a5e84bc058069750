"""``Predictor`` against ``pifpaf predict`` (the same poses, to the digit of the JSON) and
against openpifpaf's own predictions of the detector fixture."""

import json

import numpy as np
import pytest

import pifpaf_rs
from conftest import DETECTOR, FIXTURES, pifpaf


def cli_predictions(images, *flags):
    lines = pifpaf('predict', '--checkpoint', DETECTOR, '--device', 'cpu', *flags, *images).splitlines()
    return [json.loads(line)['predictions'] for line in lines]


def same_pose(ours, reference):
    """Every visible keypoint within 1 px, the same ones visible, the score within 0.01 (as
    the command's test against openpifpaf)."""
    a, b = np.array(ours['keypoints']).reshape(-1, 3), np.array(reference['keypoints']).reshape(-1, 3)
    visible = b[:, 2] > 0
    return (abs(ours['score'] - reference['score']) <= 0.01
            and np.array_equal(a[:, 2] > 0, visible)
            and bool(np.all(np.hypot(*(a[visible, :2] - b[visible, :2]).T) <= 1.0)))


def test_numpy_image_gives_the_poses_of_pifpaf_predict(images):
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321)
    expected = cli_predictions(images, '--long-edge', '321')
    for image, reference in zip(images, expected):
        predictions, gt_anns, meta = predictor.numpy_image(pifpaf_rs.read_image(image))
        assert gt_anns == []
        assert [ann.json_data() for ann in predictions] == reference, image
        assert meta['width_height'].tolist() == list(pifpaf_rs.read_image(image).shape[1::-1])
        assert meta['dataset_index'] == 0
    assert predictor.total_images == len(images)
    assert predictor.total_nn_time > 0.0


def test_images_stream_in_order_with_batches(images):
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321, batch_size=2, json_data=True)
    expected = cli_predictions(images, '--long-edge', '321', '--batch-size', '2')
    results = list(predictor.images(images))
    assert [meta['file_name'] for _, _, meta in results] == [str(i) for i in images]
    assert [meta['dataset_index'] for _, _, meta in results] == list(range(len(images)))
    assert [predictions for predictions, _, _ in results] == expected


def test_class_attributes_configure_as_in_openpifpaf(images, monkeypatch):
    monkeypatch.setattr(pifpaf_rs.Predictor, 'long_edge', 257)
    predictor = pifpaf_rs.Predictor(checkpoint=str(DETECTOR))
    assert predictor.long_edge == 257
    predictions, _, _ = predictor.image(images[0])
    assert [a.json_data() for a in predictions] == cli_predictions(images[:1], '--long-edge', '257')[0]


def test_the_poses_are_openpifpafs(images):
    """The detector fixture's predictions were made by openpifpaf.Predictor at long edge 321."""
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321)
    matched = n_reference = n_ours = 0
    for image in images:
        reference = json.loads((FIXTURES / 'detector' / 'predictions' / f'{image.name}.predictions.json').read_text())
        ours = [a.json_data() for a in predictor.image(image)[0]]
        used = set()
        for pose in reference:
            found = next((i for i, o in enumerate(ours) if i not in used and same_pose(o, pose)), None)
            if found is not None:
                used.add(found)
                matched += 1
        n_reference += len(reference)
        n_ours += len(ours)
    assert n_reference > 0
    assert matched >= 0.95 * n_reference
    assert abs(n_ours - n_reference) <= 0.05 * n_reference


def test_an_annotation_has_openpifpafs_attributes(images):
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321)
    predictions, _, _ = predictor.image(images[0])
    ann = predictions[0]
    assert ann.data.shape == (17, 3) and ann.data.dtype == np.float32
    assert ann.joint_scales.shape == (17,)
    assert ann.keypoints[0] == 'nose' and len(ann.keypoints) == 17
    assert (16, 14) in ann.skeleton and len(ann.skeleton) == 19
    assert ann.category_id == 1 and ann.id_ is None
    assert set(ann.json_data()) == {'keypoints', 'bbox', 'score', 'category_id'}
    assert ann.bbox().shape == (4,)
    assert ann.json_data()['bbox'] == [round(float(v), 2) for v in ann.bbox()]
    # `data` is one array: changes to it show in json_data, as in openpifpaf
    ann.data[:, 2] = 0.0
    assert ann.json_data()['keypoints'][2::3] == [0.0] * 17
    assert 'Annotation(score=' in repr(ann)


def test_pil_images_are_predicted_as_arrays(images):
    PIL = pytest.importorskip('PIL.Image')
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321)
    image = PIL.open(images[1])
    ours, _, _ = predictor.pil_image(image)
    again, _, _ = predictor.numpy_image(np.asarray(image.convert('RGB')))
    assert [a.json_data() for a in ours] == [a.json_data() for a in again]
    with open(images[1], 'rb') as f:
        from_file, _, _ = predictor.image_file(f)
    assert [a.json_data() for a in from_file] == [a.json_data() for a in predictor.image(images[1])[0]]


def test_decoder_options_are_keyword_arguments(images):
    strict = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321, seed_threshold=0.9, instance_threshold=0.5)
    expected = cli_predictions(images[:1], '--long-edge', '321', '--seed-threshold', '0.9', '--instance-threshold', '0.5')
    assert [a.json_data() for a in strict.image(images[0])[0]] == expected[0]


def test_an_annotation_made_and_set_as_in_openpifpaf():
    keypoints = ['a', 'b', 'c']
    ann = pifpaf_rs.Annotation(keypoints, [(1, 2), (2, 3)], categories=['thing'], score_weights=[3.0, 1.0, 1.0])
    assert ann.data.shape == (3, 3) and not ann.data.any() and ann.score == 0.0
    data = np.array([[1.0, 2.0, 0.9], [3.0, 4.0, 0.5], [0.0, 0.0, 0.0]], dtype=np.float32)
    same = ann.set(data, np.array([1.0, 1.0, 0.0], dtype=np.float32))
    assert same is ann and ann.category == 'thing'
    assert ann.score == pytest.approx(0.6 * 0.9 + 0.2 * 0.5)
    assert ann.json_data()['bbox'] == [0.0, 1.0, 4.0, 4.0]
    assert ann.set(data, fixed_score=0.25).score == 0.25
    with pytest.raises(ValueError, match='1-based'):
        pifpaf_rs.Annotation(keypoints, [(0, 1)])
    with pytest.raises(ValueError, match='data'):
        ann.set(np.zeros((2, 3), dtype=np.float32))
