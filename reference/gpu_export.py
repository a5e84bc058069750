"""Networks for the GPU check (reference/gpu_check.sh), made with the reference environment.

A GPU machine has PyTorch but not openpifpaf, and a run there carries at most 64 MiB. So the
networks travel as TorchScript traces of openpifpaf 0.13.11's own modules (what its
`openpifpaf.export_torchscript` would make) with every parameter and buffer zeroed, which
compresses to almost nothing; `gpu_check.py` fills them there with the same seeded values it
writes into pifpaf's copy of the network. For each base network:

  <basenet>.pkl          the checkpoint, zeroed (openpifpaf's format; `pifpaf convert` makes the
                         safetensors file the check runs)
  <basenet>_eval_b<N>_<H>x<W>.pt   eval-mode traces (the decoder's fields; openpifpaf's head
                         crop is traced with static shapes, so one trace per input shape)
  <basenet>_train_b<N>_<H>x<W>.pt  a training-mode trace (raw head outputs, BatchNorm on batch
                         statistics)

  REF/bin/python reference/gpu_export.py --out DIR [--basenet shufflenetv2k16 --basenet resnet50]
      [--eval 1x481x641 --eval 8x481x641] [--train 8x385x385]
"""
import argparse
import json
import os

import torch

import openpifpaf
from openpifpaf.plugins.coco import CocoKp


def shape(text):
    n, h, w = (int(v) for v in text.split('x'))
    return n, h, w


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--out', required=True)
    parser.add_argument('--basenet', action='append')
    parser.add_argument('--eval', action='append', type=shape)
    parser.add_argument('--train', action='append', type=shape)
    args = parser.parse_args()
    basenets = args.basenet or ['shufflenetv2k16', 'resnet50']
    evals = args.eval or [(1, 481, 641), (8, 481, 641)]
    trains = args.train or [(8, 385, 385)]
    torch.set_num_threads(2)
    for base in (openpifpaf.network.basenetworks.Resnet, openpifpaf.network.basenetworks.ShuffleNetV2):
        base.pretrained = False
    os.makedirs(args.out, exist_ok=True)
    CocoKp.upsample_stride = 2  # as the published COCO checkpoints
    made = {}
    for basenet in basenets:
        net, _ = openpifpaf.network.Factory(base_name=basenet).factory(head_metas=CocoKp().head_metas)
        with torch.no_grad():
            for tensor in list(net.parameters()) + list(net.buffers()):
                tensor.zero_()
        torch.save({'model': net, 'epoch': 0, 'meta': {'gpu check': 'zeroed; gpu_check.py fills it'}},
                   os.path.join(args.out, basenet + '.pkl'))
        files = []
        for mode, shapes in (('eval', evals), ('train', trains)):
            net.train(mode == 'train')
            for n, h, w in shapes:
                name = f'{basenet}_{mode}_b{n}_{h}x{w}.pt'
                with torch.set_grad_enabled(mode == 'train'):
                    traced = torch.jit.trace(net, torch.zeros(n, 3, h, w), check_trace=False)
                traced.save(os.path.join(args.out, name))
                files.append(name)
        made[basenet] = files
    print(json.dumps(made))


if __name__ == '__main__':
    main()
