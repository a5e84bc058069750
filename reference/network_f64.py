"""The float64 forward pass of a network fixture, for judging float32 differences.

Deep random networks amplify float32 rounding: openpifpaf's own float32 output can be 1e-3 off
the exact (float64) result. This writes DIR/head<i>_f64.npy, the eval-mode outputs of the
checkpoint DIR/<basenet>.pkl run in float64 on DIR/input.npy, so that the parity test can check
that our float32 output is no further from the exact result than PyTorch's is.

  python network_f64.py DIR BASENET
"""
import sys

import numpy as np
import torch

from openpifpaf.network import model_migration


def main():
    directory, basenet = sys.argv[1], sys.argv[2]
    net = torch.load('{}/{}.pkl'.format(directory, basenet), map_location='cpu')['model']
    model_migration.model_migration(net)
    net.eval().double()
    x = torch.from_numpy(np.load('{}/input.npy'.format(directory))).double()
    with torch.no_grad():
        outputs = net(x)
    for i, output in enumerate(outputs):
        np.save('{}/head{}_f64.npy'.format(directory, i), output.numpy())


if __name__ == '__main__':
    main()
