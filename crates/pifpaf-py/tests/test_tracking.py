"""Tracking: ``FieldTracker`` on the tracking fixture's fields against openpifpaf's
``TrackingPose`` (the same track ids in the same order, keypoints within 0.01 px, scores
within 1e-4), and ``Tracker`` on frames against ``pifpaf video`` with the tracking network."""

import json

import numpy as np
import pytest

import pifpaf_rs
from conftest import DETECTOR, FIXTURES, TRACKING_NETWORK, detector_images, pifpaf


@pytest.mark.parametrize('sequence', ['seq-val217285', 'seq-val350679-noise02'])
def test_field_tracker_tracks_as_openpifpaf(sequence):
    directory = FIXTURES / 'tracking' / sequence
    meta = json.loads((directory / 'meta.json').read_text())
    tracker = pifpaf_rs.FieldTracker(dataset='posetrack2018', stride=meta['stride'])
    n_poses = 0
    for frame in range(meta['frames']):
        fields = np.load(directory / f'frame{frame}' / 'fields.npz')
        ours = tracker.decode(fields['cif'], fields['caf'], fields['tcaf'])
        reference = json.loads((directory / f'frame{frame}' / 'tracked.json').read_text())
        assert [a.id_ for a in ours] == [r['track_id'] for r in reference], frame
        for a, r in zip(ours, reference):
            ref = np.array(r['keypoints'], dtype=np.float32).reshape(-1, 3)
            assert abs(a.score - r['score']) <= 1e-4
            assert np.all(np.abs(a.data[:, 2] - ref[:, 2]) <= 1e-4)
            assert np.all(np.abs(a.data[:, :2] - ref[:, :2]) <= 0.01)
        n_poses += len(reference)
    assert n_poses > 0
    tracker.reset()
    fields = np.load(directory / 'frame0' / 'fields.npz')
    restarted = tracker.decode(fields['cif'], fields['caf'], fields['tcaf'])
    first = json.loads((directory / 'frame0' / 'tracked.json').read_text())
    assert [a.id_ for a in restarted] == [r['track_id'] for r in first]


@pytest.mark.parametrize('network', ['detector', 'tracking'])
def test_tracker_tracks_frames_as_pifpaf_video(tmp_path, network):
    """The detector (a single-image network: ``posesimilarity``) on frames with people, and the
    tracking network fixture (``trackingpose`` through its TCAF; its weights find nobody on
    these frames) each as ``pifpaf video``."""
    checkpoint, long_edge = (DETECTOR, 321) if network == 'detector' else (TRACKING_NETWORK, 161)
    images = detector_images()
    for i, frame in enumerate([images[0], images[0], images[1], images[1]]):
        (tmp_path / f'{i:03}.jpg').symlink_to(frame)
    lines = pifpaf('video', '--source', tmp_path, '--checkpoint', checkpoint, '--device', 'cpu',
                   '--long-edge', long_edge).splitlines()
    expected = [json.loads(line)['predictions'] for line in lines]
    tracker = pifpaf_rs.Tracker(checkpoint, long_edge=long_edge)
    ours = [[a.json_data() for a in predictions] for predictions, _ in tracker.images(sorted(tmp_path.iterdir()))]
    assert ours == expected
    if network == 'detector':
        assert all(expected) and all('id_' in pose for frame in expected for pose in frame)
        tracker.reset()
        again = [[a.json_data() for a in predictions] for predictions, _ in tracker.images(sorted(tmp_path.iterdir()))]
        assert again == expected
