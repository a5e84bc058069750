"""Tiny openpifpaf checkpoints in the published format, and broken variants of them, for the
network loader's tests (crates/pifpaf-nn/tests/it/hostile.rs): a ShuffleNetV2K with stage repeats
(1, 1, 1) and 8-16 channels under COCO CIF/CAF heads (upsample 2), seeded random weights.

Written to OUT/:
  tiny.pkl              the valid checkpoint
  input.npy, head<i>.npy  a 1x3x65x97 input and the eval-mode head outputs
  shape-mismatch.pkl    one conv weight of the wrong shape
  missing-tensor.pkl    one BatchNorm without its running variance
  channel-mismatch.pkl  a 1x1 conv that expects one channel more than the block before makes
  nan-weight.pkl        a NaN in a conv weight
  process-input.pkl     an input module (openpifpaf CrossTalk) the network does not support
  extra-tensor.pkl      a parameter no module of the network reads
  head-channels.pkl     a CAF head whose convolution reads one channel more than the base
                        network gives

  python tiny_checkpoints.py --out reference/fixtures/tiny
"""
import argparse
import copy
import os

import numpy as np
import torch

import openpifpaf
from openpifpaf.network import basenetworks, heads, nets
from openpifpaf.plugins.coco import CocoKp


def tiny():
    torch.manual_seed(0)
    base = basenetworks.ShuffleNetV2K('tiny', [1, 1, 1], [8, 16, 16, 16, 16])
    metas = [copy.deepcopy(m) for m in CocoKp().head_metas[:2]]
    for i, m in enumerate(metas):
        m.base_stride = base.stride
        m.upsample_stride = 2
        m.head_index = i
    net = nets.Shell(base, [heads.CompositeField4(m, base.out_features) for m in metas])
    nets.model_defaults(net)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
                m.weight.uniform_(0.8, 1.2)
                m.bias.uniform_(-0.1, 0.1)
    return net.eval()


def save(net, path):
    torch.save({'model': net, 'epoch': 0, 'meta': {'fixture': 'tiny'}}, path)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--out', required=True)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    out = lambda name: os.path.join(args.out, name)

    net = tiny()
    save(net, out('tiny.pkl'))
    x = torch.randn(1, 3, 65, 97, generator=torch.Generator().manual_seed(1))
    np.save(out('input.npy'), x.numpy())
    with torch.no_grad():
        for i, h in enumerate(net(x)):
            np.save(out('head{}.npy'.format(i)), h.numpy())

    broken = tiny()
    conv = broken.base_net.stage3[0].branch2[0]
    conv.weight = torch.nn.Parameter(torch.zeros(conv.weight.shape[0], conv.weight.shape[1] + 1, 1, 1))
    save(broken, out('shape-mismatch.pkl'))

    broken = tiny()
    conv = broken.base_net.stage3[0].branch2[0]
    broken.base_net.stage3[0].branch2[0] = torch.nn.Conv2d(conv.in_channels + 1, conv.out_channels, 1, bias=False)
    save(broken, out('channel-mismatch.pkl'))

    broken = tiny()
    del broken.base_net.conv5[1]._buffers['running_var']
    save(broken, out('missing-tensor.pkl'))

    broken = tiny()
    with torch.no_grad():
        broken.base_net.input_block[0][0].weight[0, 0, 0, 0] = float('nan')
    save(broken, out('nan-weight.pkl'))

    broken = tiny()
    broken.process_input = nets.CrossTalk()
    save(broken, out('process-input.pkl'))

    broken = tiny()
    broken.base_net.extra = torch.nn.Parameter(torch.zeros(3))
    save(broken, out('extra-tensor.pkl'))

    save(head_channels(), out('head-channels.pkl'))


def head_channels():
    """The tiny network with a CAF head over one channel more than the base network gives."""
    broken = tiny()
    caf = broken.head_nets[1]
    broken.head_nets[1] = heads.CompositeField4(caf.meta, broken.base_net.out_features + 1)
    return broken.eval()


if __name__ == '__main__':
    main()
