"""``Predictor`` against ``pifpaf predict`` (the same poses, to the digit of the JSON) and
against openpifpaf's own predictions of the detector fixture."""

import argparse
import json
import math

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


def test_numpy_images_of_any_layout_give_the_same_poses(images):
    """C-contiguous arrays are read where they lie, others copied: the same poses either way."""
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321)
    array = pifpaf_rs.read_image(images[0])
    expected = [a.json_data() for a in predictor.numpy_image(array)[0]]
    reversed_view = np.ascontiguousarray(array[:, ::-1])[:, ::-1]
    read_only = array.copy()
    read_only.setflags(write=False)
    for layout in (np.asfortranarray(array), reversed_view, read_only, np.ascontiguousarray(array[::1, :, :])):
        assert [a.json_data() for a in predictor.numpy_image(layout)[0]] == expected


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


def test_cli_and_configure_set_the_class_attributes(images, monkeypatch):
    for name in ('batch_size', 'device', 'fast_rescaling', 'loader_workers', 'long_edge'):
        monkeypatch.setattr(pifpaf_rs.Predictor, name, getattr(pifpaf_rs.Predictor, name))
    parser = argparse.ArgumentParser()
    pifpaf_rs.Predictor.cli(parser)
    parser.add_argument('--device', default='cpu')
    pifpaf_rs.Predictor.configure(parser.parse_args(['--long-edge', '257', '--batch-size', '2']))
    assert (pifpaf_rs.Predictor.long_edge, pifpaf_rs.Predictor.batch_size) == (257, 2)
    predictions = [p for p, _, _ in pifpaf_rs.Predictor(checkpoint=DETECTOR).images(images[:2])]
    expected = cli_predictions(images[:2], '--long-edge', '257', '--batch-size', '2')
    assert [[a.json_data() for a in p] for p in predictions] == expected
    skipped = argparse.ArgumentParser()
    pifpaf_rs.Predictor.cli(skipped, skip_batch_size=True, skip_loader_workers=True)
    assert not hasattr(skipped.parse_args([]), 'batch_size')


def test_meta_has_openpifpafs_keys_and_values(images):
    """openpifpaf 0.13.11's meta of the first detector image (640 x 422) at long edge 321."""
    predictor = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321)
    _, _, meta = predictor.numpy_image(pifpaf_rs.read_image(images[0]))
    assert set(meta) == {'dataset_index', 'offset', 'scale', 'rotation', 'valid_area', 'hflip', 'width_height'}
    assert meta['offset'].tolist() == [0.0, -7.0]
    assert meta['scale'] == pytest.approx([0.50078247, 0.49881235])
    assert meta['valid_area'] == pytest.approx([0.0, 7.0, 320.0, 210.0])
    assert meta['rotation'] == {'angle': 0.0, 'width': None, 'height': None}
    assert meta['hflip'] is False and meta['width_height'].tolist() == [640, 422]
    _, _, from_file = predictor.image(images[0])
    assert set(from_file) == set(meta) | {'file_name'}
    # the poses are in the image's pixels already: the input's poses come back to them
    predictions, _, _ = predictor.numpy_image(pifpaf_rs.read_image(images[0]))
    ann = predictions[0]
    into_input = pifpaf_rs.Annotation(ann.keypoints, ann.skeleton).set(
        np.column_stack([ann.data[:, :2] * meta['scale'] - meta['offset'], ann.data[:, 2]]).astype(np.float32),
        ann.joint_scales * np.float32(meta['scale'][0]))
    back = into_input.inverse_transform(meta)
    assert np.allclose(back.data, ann.data, atol=1e-3) and np.allclose(back.joint_scales, ann.joint_scales, atol=1e-4)


def test_annotation_methods_are_openpifpafs():
    keypoints = ['a', 'b', 'c']
    ann = pifpaf_rs.Annotation(keypoints, [(1, 2), (2, 3)], categories=['thing'])
    assert ann.categories == ['thing']
    data = np.array([[10.0, 20.0, 0.9], [30.0, 60.0, 0.3], [0.0, 0.0, 0.0]], dtype=np.float32)
    ann.set(data, np.array([2.0, 4.0, 1.0], dtype=np.float32))
    assert ann.scale() == 0.0  # one keypoint above 0.5: a box of no size
    assert ann.scale(v_th=0.1) == 40.0
    assert ann.fixed_score is None and ann.score == pytest.approx((0.9 + 0.3) / 3)
    assert ann.add(-1, [5.0, 7.0, 0.6]) is ann and ann.data[2].tolist() == pytest.approx([5.0, 7.0, 0.6])
    assert ann.score == pytest.approx((0.9 + 0.6 + 0.3) / 3)
    assert ann.scale() == 13.0
    with pytest.raises(ValueError, match='joint_i'):
        ann.add(3, [0.0, 0.0, 0.0])
    assert ann.bbox().tolist() == pifpaf_rs.Annotation.bbox_from_keypoints(ann.data, ann.joint_scales).tolist()
    assert pifpaf_rs.Annotation.bbox_from_keypoints(ann.data.astype(np.float64), [2, 4, 1]).tolist() == [4.0, 6.0, 30.0, 58.0]
    assert pifpaf_rs.Annotation.bbox_from_keypoints(np.zeros((2, 3)), np.zeros(2)).tolist() == [0.0] * 4
    ann.rescale(2.0)
    assert ann.data[:, :2].tolist() == [[20.0, 40.0], [60.0, 120.0], [10.0, 14.0]]
    assert ann.joint_scales.tolist() == [4.0, 8.0, 2.0]
    ann.rescale((0.5, 0.25))
    assert ann.data[:, :2].tolist() == [[10.0, 10.0], [30.0, 30.0], [5.0, 3.5]]
    assert ann.joint_scales.tolist() == pytest.approx([1.5, 3.0, 0.75])
    # json_data's digits, as openpifpaf rounds them
    ann.data = [[1.23456, 2.0, 0.5], [0.0, 0.0, 0.004], [1.0, 1.0, 0.0]]
    assert ann.data.dtype == np.float32 and ann.json_data(coordinate_digits=3)['keypoints'][:6] == [
        1.235, 2.0, 0.5, 0.0, 0.0, 0.01]
    assert ann.json_data()['keypoints'][0] == 1.23
    with pytest.raises(ValueError, match='data'):
        ann.data = np.zeros((2, 3), dtype=np.float32)
    with pytest.raises(ValueError, match='joint_scales'):
        ann.joint_scales = np.zeros(4, dtype=np.float32)


def test_inverse_transform_undoes_rotation_offset_scale_and_flip():
    ann = pifpaf_rs.Annotation(['a', 'b'], [(1, 2)]).set(
        np.array([[10.0, 4.0, 0.8], [2.0, 6.0, 0.4]], dtype=np.float32), np.array([2.0, 1.0], dtype=np.float32))
    meta = {'offset': np.array([-2.0, 3.0]), 'scale': np.array([0.5, 0.25]), 'hflip': False,
            'rotation': {'angle': 0.0, 'width': None, 'height': None}, 'width_height': np.array([100, 80])}
    back = ann.inverse_transform(meta)
    assert back is not ann and ann.data[0, 0] == 10.0
    assert np.allclose(back.data, [[16.0, 28.0, 0.8], [0.0, 36.0, 0.4]])
    assert back.joint_scales.tolist() == [4.0, 2.0] and back.score == ann.score
    flipped = ann.inverse_transform({**meta, 'hflip': True, 'horizontal_swap': lambda d: d[::-1].copy()})
    assert np.allclose(flipped.data, [[99.0, 36.0, 0.4], [83.0, 28.0, 0.8]])
    # rotated by 90 degrees about the middle of a 5 x 9 input first
    rotated = ann.inverse_transform({**meta, 'rotation': {'angle': 90.0, 'width': 5, 'height': 9}})
    cx, cy, a = 2.0, 4.0, math.radians(-90.0)
    expected = [[cx + math.cos(a) * (x - cx) + math.sin(a) * (y - cy), cy - math.sin(a) * (x - cx) + math.cos(a) * (y - cy)]
                for x, y in [(10.0, 4.0), (2.0, 6.0)]]
    expected = [[(x - 2.0) / 0.5, (y + 3.0) / 0.25] for x, y in expected]
    assert np.allclose(rotated.data[:, :2], expected, atol=1e-4)
    with pytest.raises(ValueError, match='offset'):
        ann.inverse_transform({'scale': [1.0, 1.0]})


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
    # the decoder's score is the keypoints' score, which follows `data` as openpifpaf's does
    assert ann.fixed_score is None and ann.score > 0.0
    # `data` is one array: changes to it show in json_data, as in openpifpaf
    ann.data[:, 2] = 0.0
    assert ann.json_data()['keypoints'][2::3] == [0.0] * 17
    assert ann.score == 0.0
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
