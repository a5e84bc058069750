"""Bad input raises a clean exception carrying the Rust message: no crash, nothing run."""

import pickle
import zipfile

import numpy as np
import pytest

import pifpaf_rs
from conftest import DETECTOR, FIXTURES


@pytest.fixture(scope='module')
def predictor():
    return pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=161)


def test_images_of_the_wrong_dtype_or_shape(predictor):
    with pytest.raises(TypeError, match='uint8'):
        predictor.numpy_image(np.zeros((10, 10, 3), dtype=np.float32))
    with pytest.raises(TypeError, match='uint8'):
        predictor.numpy_image([[1, 2, 3]])
    with pytest.raises(ValueError, match='shape'):
        predictor.numpy_image(np.zeros((10, 10, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match='each side'):
        predictor.numpy_image(np.zeros((0, 10, 3), dtype=np.uint8))


def test_missing_and_corrupt_images(predictor, tmp_path):
    with pytest.raises(FileNotFoundError, match='missing.jpg'):
        predictor.image(tmp_path / 'missing.jpg')
    corrupt = tmp_path / 'corrupt.jpg'
    corrupt.write_bytes(b'\xff\xd8\xff\xe0 not a jpeg')
    with pytest.raises(ValueError, match='corrupt.jpg'):
        predictor.image(corrupt)
    with pytest.raises(ValueError, match='bytes.jpg'):
        pifpaf_rs.decode_image(b'\x89PNG\r\n\x1a\n truncated', 'bytes.jpg')


def test_missing_and_hostile_checkpoints(tmp_path):
    with pytest.raises((FileNotFoundError, ValueError), match='missing.pkl'):
        pifpaf_rs.Predictor(checkpoint=tmp_path / 'missing.pkl')
    marker = tmp_path / 'pwned'

    class Exploit:
        def __reduce__(self):
            import os
            return (os.system, (f'touch {marker}',))

    hostile = tmp_path / 'hostile.pkl'
    with zipfile.ZipFile(hostile, 'w') as archive:
        archive.writestr('archive/data.pkl', pickle.dumps(Exploit(), protocol=2))
    with pytest.raises(ValueError, match='hostile.pkl'):
        pifpaf_rs.Predictor(checkpoint=hostile)
    assert not marker.exists()


def test_bad_decoder_options():
    with pytest.raises(ValueError, match='seed_treshold'):
        pifpaf_rs.Predictor(checkpoint=DETECTOR, seed_treshold=0.5)
    with pytest.raises(ValueError, match='connection_method'):
        pifpaf_rs.Decoder(connection_method='best')
    with pytest.raises(ValueError, match='dataset'):
        pifpaf_rs.Decoder(dataset='horses')
    with pytest.raises(TypeError, match='seed_threshold'):
        pifpaf_rs.Decoder(seed_threshold=[0.5])


def test_bad_fields():
    fields = np.load(FIXTURES / 'decoder' / 'val-clean' / '109313' / 'fields.npz')
    with pytest.raises(ValueError, match='cif'):
        pifpaf_rs.decode(fields['cif'][:5], fields['caf'])
    with pytest.raises(TypeError, match='float32'):
        pifpaf_rs.decode(fields['cif'].astype(np.float64), fields['caf'])
    # a NaN where the decoder reads it (every x offset) is an error naming the field and cell
    nan = fields['cif'].copy()
    nan[:, 1] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        pifpaf_rs.decode(nan, fields['caf'])


def test_bad_predictions_for_a_metric(tmp_path):
    gt = FIXTURES.parent.parent / 'data' / 'coco-mini' / 'annotations' / 'person_keypoints_val2017.json'
    with pytest.raises(ValueError, match='predictions'):
        pifpaf_rs.eval_coco(gt, [{'image_id': 'one'}])
    with pytest.raises(FileNotFoundError):
        pifpaf_rs.eval_coco(tmp_path / 'nothing.json', [])
