"""Poses for a folder of images on a Dask cluster: each worker loads the network once and
predicts the images it is given; the results come back in the folder's order.

    python dask_folder.py FOLDER [--checkpoint shufflenetv2k16] [--long-edge 641]
                                 [--scheduler tcp://HOST:8786 | --workers 2]

prints one JSON line per image, ``{"image": PATH, "predictions": [...]}``, as ``pifpaf
predict``. Without ``--scheduler`` it starts a local cluster of ``--workers`` processes.
"""

import argparse
import functools
import json
import pathlib

import pifpaf_rs


@functools.lru_cache(maxsize=None)
def predictor(checkpoint, long_edge):
    """The worker's predictor, loaded on its first task."""
    return pifpaf_rs.Predictor(checkpoint=checkpoint, long_edge=long_edge, json_data=True)


def predict_file(path, checkpoint='shufflenetv2k16', long_edge=None):
    """One image's poses, as openpifpaf's JSON."""
    predictions, _, _ = predictor(checkpoint, long_edge).image(path)
    return path, predictions


def predict_folder(client, paths, checkpoint, long_edge):
    """Every image's poses, computed on the cluster of ``client``, in the order of ``paths``."""
    task = functools.partial(predict_file, checkpoint=checkpoint, long_edge=long_edge)
    return client.gather(client.map(task, paths))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n', 1)[0])
    parser.add_argument('folder', type=pathlib.Path)
    parser.add_argument('--checkpoint', default='shufflenetv2k16')
    parser.add_argument('--long-edge', type=int)
    parser.add_argument('--scheduler', help='a running scheduler; default: a local cluster')
    parser.add_argument('--workers', type=int, default=2, help='processes of the local cluster')
    args = parser.parse_args()
    import distributed  # pylint: disable=import-outside-toplevel

    paths = sorted(str(p) for p in args.folder.iterdir() if p.suffix.lower() in {'.jpg', '.jpeg', '.png'})
    if args.scheduler:
        cluster = None
        client = distributed.Client(args.scheduler)
    else:
        cluster = distributed.LocalCluster(n_workers=args.workers, threads_per_worker=1, dashboard_address=None)
        client = distributed.Client(cluster)
    with client:
        for path, predictions in predict_folder(client, paths, args.checkpoint, args.long_edge):
            print(json.dumps({'image': path, 'predictions': predictions}))
    if cluster is not None:
        cluster.close()


if __name__ == '__main__':
    main()
