"""The float64 forward pass of a network fixture, for judging float32 differences.

Deep random networks amplify float32 rounding: openpifpaf's own float32 output can be 1e-3 off
the exact (float64) result. This writes DIR/head<i>_f64.npy, the eval-mode outputs of the
checkpoint DIR/<basenet>.pkl run in float64 on DIR/input.npy, so that the parity test can check
that our float32 output is no further from the exact result than PyTorch's is. For a tracking
fixture (DIR/input_frame1.npy, input_frame2.npy) it runs the two frames in order, the network's
feature cache linking them, and writes DIR/head<i>_frame<k>_f64.npy.

  python network_f64.py DIR BASENET
"""
import os
import sys

import numpy as np
import torch

from openpifpaf.network import model_migration


def main():
    directory, basenet = sys.argv[1], sys.argv[2]
    net = torch.load('{}/{}.pkl'.format(directory, basenet), map_location='cpu')['model']
    model_migration.model_migration(net)
    net.eval().double()
    frames = [('', 'input.npy')]
    if os.path.isfile(os.path.join(directory, 'input_frame1.npy')):
        frames = [('_frame{}'.format(k), 'input_frame{}.npy'.format(k)) for k in (1, 2)]
    for suffix, name in frames:
        x = torch.from_numpy(np.load(os.path.join(directory, name))).double()
        with torch.no_grad():
            outputs = net(x)
        for i, output in enumerate(outputs):
            np.save(os.path.join(directory, 'head{}{}_f64.npy'.format(i, suffix)), output.numpy())


if __name__ == '__main__':
    main()
