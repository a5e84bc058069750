"""Paths for the tests: the fixtures beside the repository (``../shared``, or
``PIFPAF_SHARED``) and the ``pifpaf`` binary the results are compared with (``PIFPAF_BIN``,
by default the workspace's debug build, which ``cargo test`` makes)."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
SHARED = pathlib.Path(os.environ.get('PIFPAF_SHARED', ROOT.parent / 'shared'))
FIXTURES = SHARED / 'reference' / 'fixtures'
DETECTOR = FIXTURES / 'detector' / 'shufflenetv2k16-detector.pkl'
TRACKING_NETWORK = FIXTURES / 'network' / 'tshufflenetv2k16' / 'tshufflenetv2k16.pkl'


def detector_images():
    """The coco-mini images the detector fixture's heads were fitted to."""
    ids = json.loads((FIXTURES / 'detector' / 'meta.json').read_text())['ids']
    return [SHARED / 'data' / 'coco-mini' / 'train2017' / f'{i:012}.jpg' for i in ids]


def pifpaf(*args):
    """Runs the ``pifpaf`` binary; its standard output."""
    binary = os.environ.get('PIFPAF_BIN', str(ROOT / 'target' / 'debug' / 'pifpaf'))
    done = subprocess.run([binary, *map(str, args)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope='session')
def images():
    return detector_images()
