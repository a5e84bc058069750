"""Times PyTorch eager on an openpifpaf checkpoint, as `pifpaf bench forward` does: the model
as openpifpaf's factory loads it (model_migration, eval mode), torch.no_grad, the same input
(an .npy or the same synthetic HEIGHTxWIDTH pattern), two untimed passes, then the median of
--repeat passes. Prints one JSON object.

  REF/bin/python reference/bench_forward.py --checkpoint CKPT (--input X.npy | --size 481x641) [--threads 2]
"""
import argparse
import json
import time

import numpy as np
import torch

from openpifpaf.network import model_migration


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--checkpoint', required=True)
    parser.add_argument('--input')
    parser.add_argument('--size')
    parser.add_argument('--repeat', type=int, default=10)
    parser.add_argument('--threads', type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    net = torch.load(args.checkpoint, map_location='cpu')['model']
    model_migration.model_migration(net)
    net.eval()
    if args.input:
        x = torch.from_numpy(np.load(args.input))
    else:
        h, w = (int(v) for v in args.size.split('x'))
        i = np.arange(3 * h * w)
        x = np.sin((i % w) * 0.01) + np.cos((i // w) * 0.013)
        x = torch.from_numpy(x.astype(np.float32).reshape(1, 3, h, w))
    times = []
    with torch.no_grad():
        for run in range(args.repeat + 2):
            start = time.perf_counter()
            net(x)
            if run >= 2:
                times.append((time.perf_counter() - start) * 1e3)
    print(json.dumps({'input': list(x.shape), 'median_ms': float(np.median(times)), 'min_ms': min(times)}))


if __name__ == '__main__':
    main()
