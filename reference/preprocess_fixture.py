"""Pillow's bilinear rescale as openpifpaf's predictor applies it (RescaleAbsolute with
--long-edge; Pillow, no OpenCV in the reference environment), for the preprocessing parity
test of crates/pifpaf/tests/it/preprocess_parity.rs.

Writes OUT/<image file name>-<edge>.npy: uint8 (H, W, 3), the rescaled RGB image before padding.

  python preprocess_fixture.py --edge 321 --out reference/fixtures/preprocess IMAGE...
"""
import argparse
import os

import numpy as np
import PIL.Image

import openpifpaf


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('images', nargs='+')
    parser.add_argument('--edge', type=int, default=321)
    parser.add_argument('--out', required=True)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rescale = openpifpaf.transforms.RescaleAbsolute(args.edge, fast=True)
    for path in args.images:
        image = PIL.Image.open(path).convert('RGB')
        meta = {'offset': np.zeros(2), 'scale': np.ones(2), 'valid_area': np.zeros(4)}
        rescaled, _, meta = rescale(image, [], meta)
        name = '{}-{}.npy'.format(os.path.basename(path), args.edge)
        np.save(os.path.join(args.out, name), np.asarray(rescaled))
        print(name, image.size, '->', rescaled.size, 'scale', meta['scale'])


if __name__ == '__main__':
    main()
