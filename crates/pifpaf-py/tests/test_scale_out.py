"""A folder of images mapped over a local Dask cluster of two worker processes with the
example ``examples/dask_folder.py``: the same poses as the sequential run, the way an
archive is processed on many machines."""

import sys

import pytest

import pifpaf_rs
from conftest import DETECTOR, ROOT, detector_images

distributed = pytest.importorskip('distributed')
EXAMPLES = ROOT / 'crates' / 'pifpaf-py' / 'examples'


def test_a_dask_cluster_gives_the_sequential_poses(monkeypatch):
    # the workers import the example's module as the client does
    monkeypatch.setenv('PYTHONPATH', str(EXAMPLES))
    monkeypatch.syspath_prepend(str(EXAMPLES))
    dask_folder = pytest.importorskip('dask_folder')
    paths = [str(p) for p in detector_images()]
    sequential = pifpaf_rs.Predictor(checkpoint=DETECTOR, long_edge=321, json_data=True)
    expected = [predictions for predictions, _, _ in sequential.images(paths)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        results = dask_folder.predict_folder(client, paths, str(DETECTOR), 321)
        workers = client.run(lambda: sys.modules.get('dask_folder') is not None)
    assert [path for path, _ in results] == paths
    assert [predictions for _, predictions in results] == expected
    assert any(expected)
    assert len(workers) == 2
