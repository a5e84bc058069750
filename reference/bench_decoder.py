"""Times openpifpaf 0.13.11's CifCaf decoder on fixture fields, as `pifpaf bench decoder` does.

For every case directory (<image>/fields.npz + meta.json, made by decoder_fixture.py) it decodes
each image `--repeat` times, keeps the fastest, and prints one JSON object per case with the
median and mean milliseconds per image. The decoder is called as the fixture made it:
`decoder([cif, caf])`, i.e. the C++ core plus openpifpaf's Python wrapper that builds the
Annotation objects. torch runs single-threaded.

  REF/bin/python reference/bench_decoder.py CASE_DIR... [--repeat 5]
"""
import argparse
import copy
import json
import os
import time

import numpy as np
import torch

import openpifpaf
from openpifpaf.plugins.coco import CocoKp


def make_decoder(parser, force_complete):
    datamodule = CocoKp()
    cif_meta, caf_meta = (copy.deepcopy(m) for m in datamodule.head_metas[:2])
    for i, m in enumerate((cif_meta, caf_meta)):
        m.base_stride = 16
        m.upsample_stride = 2
        m.head_index = i
    args = parser.parse_args(['--force-complete-pose'] if force_complete else [])
    openpifpaf.decoder.configure(args)
    return openpifpaf.decoder.CifCaf([cif_meta], [caf_meta])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('cases', nargs='+')
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.ops.openpifpaf.set_quiet(True)
    # openpifpaf's cli() asserts the decoder's default state: build the parser once
    decoder_parser = argparse.ArgumentParser()
    openpifpaf.decoder.cli(decoder_parser)

    for case in args.cases:
        images = sorted(d for d in os.listdir(case) if os.path.isfile(os.path.join(case, d, 'fields.npz')))
        times = []
        for image in images:
            with open(os.path.join(case, image, 'meta.json')) as f:
                meta = json.load(f)
            decoder = make_decoder(decoder_parser, meta['force_complete_pose'])
            fields = np.load(os.path.join(case, image, 'fields.npz'))
            cif, caf = torch.from_numpy(fields['cif']), torch.from_numpy(fields['caf'])
            best = float('inf')
            for _ in range(max(1, args.repeat)):
                start = time.perf_counter()
                decoder([cif, caf])
                best = min(best, (time.perf_counter() - start) * 1000.0)
            times.append(best)
        print(json.dumps({'case': case, 'images': len(times),
                          'median_ms': float(np.median(times)), 'mean_ms': float(np.mean(times))}))


if __name__ == '__main__':
    main()
