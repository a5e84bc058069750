"""openpifpaf 0.13.11's rotations and blurs on a small coco-mini image with its people, for the
parity tests in crates/pifpaf/src/augment/{rotate,blur}.rs.

Writes OUT/input.npy (uint8 (H, W, 3): 000000000790.jpg shrunk to a long edge of 160, Pillow
bilinear), OUT/input-square.npy (its left square), OUT/cases.json and OUT/<case>.npy (each
case's output image). A case is one transform at a fixed angle or sigma:

- `rotate` cases call `openpifpaf.transforms.rotate.rotate` (scipy.ndimage.rotate, cubic
  spline, `reshape=False`; the swaps for 90, 180, 270 degrees on a square image), with
  `prepad` first `_prepad` (a `CenterPad` to the rotated image's bounding size);
- `blur` cases `Blur` (scipy.ndimage.gaussian_filter, sigma `5 U`) and `hblur` cases
  `HorizontalBlur` (gaussian_filter1d along x, sigma `5 (0.8 + 0.4 U)`).

The random fill values (`torch.randint(0, 255)`) and sigmas the transforms draw are recorded
next to the results: `pad_fill`, `fill`, `sigma`. Keypoints, boxes and valid areas before and
after are in `cases.json`.

  python reference/rotate_fixture.py --out reference/fixtures/rotate
"""
import argparse
import copy
import json
import os

import numpy as np
import PIL.Image
import torch

import openpifpaf
from openpifpaf.transforms import rotate as rotate_module

SHARED = os.path.join(os.path.dirname(__file__), '..', '..', 'shared')
IMAGE_ID = 790


def people(scale, crop=None):
    path = os.path.join(SHARED, 'data/coco-mini/annotations/person_keypoints_train2017.json')
    coco = json.load(open(path))
    anns = []
    for ann in coco['annotations']:
        if ann['image_id'] != IMAGE_ID:
            continue
        keypoints = np.array(ann['keypoints'], dtype=np.float32).reshape(-1, 3)
        keypoints[:, :2] *= scale
        bbox = np.array(ann['bbox'], dtype=np.float32) * scale
        anns.append({'keypoints': keypoints, 'bbox': bbox, 'iscrowd': ann['iscrowd']})
    return anns


def meta_of(image):
    w, h = image.size
    return {'offset': np.zeros(2), 'scale': np.ones(2), 'rotation': {'angle': 0.0},
            'valid_area': np.array([0.0, 0.0, w - 1.0, h - 1.0]), 'hflip': False}


def draws(seed, count, draw):
    torch.manual_seed(seed)
    return [draw() for _ in range(count)]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--out', required=True)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)

    original = PIL.Image.open(os.path.join(
        SHARED, 'data/coco-mini/train2017/{:012d}.jpg'.format(IMAGE_ID))).convert('RGB')
    scale = 160.0 / max(original.size)
    size = (round(original.size[0] * scale), round(original.size[1] * scale))
    image = original.resize(size, PIL.Image.BILINEAR)
    square = image.crop((0, 0, min(size), min(size)))
    np.save(os.path.join(args.out, 'input.npy'), np.asarray(image))
    np.save(os.path.join(args.out, 'input-square.npy'), np.asarray(square))
    inputs = {'input': image, 'input-square': square}

    randint = lambda: int(torch.randint(0, 255, (1,)).item())  # noqa: E731
    rand = lambda: float(torch.rand(1).item())  # noqa: E731
    cases = []
    seed = 0
    for source, angle, prepad in [
            ('input-square', 90.0, False), ('input-square', 180.0, False),
            ('input-square', 270.0, False), ('input', 90.0, False), ('input', 180.0, False),
            ('input', 17.5, False), ('input', -23.25, True), ('input', 33.0, True),
            ('input', 0.2, True), ('input-square', 271.5, True)]:
        seed += 1
        image = inputs[source]
        anns = people(scale)
        meta = meta_of(image)
        case = {'name': 'rotate-{}'.format(seed), 'kind': 'rotate', 'input': source,
                'angle': angle, 'prepad': prepad}
        fast = image.size[0] == image.size[1] and angle in (90.0, 180.0, 270.0)
        padded = prepad and abs(angle) >= 0.3
        fills = draws(seed, int(padded) + int(not fast), randint)
        case['pad_fill'] = fills[0] if padded else None
        case['fill'] = fills[-1] if not fast else None
        case['anns_in'] = [{'keypoints': a['keypoints'].tolist(), 'bbox': a['bbox'].tolist()}
                           for a in anns]
        case['valid_area_in'] = meta['valid_area'].tolist()
        torch.manual_seed(seed)
        if prepad:
            image, anns, meta = rotate_module._prepad(image, anns, meta, angle)
        image, anns, meta = rotate_module.rotate(image, anns, meta, angle)
        finish(args.out, case, image, anns, meta, cases)

    for kind, transform in [('blur', openpifpaf.transforms.Blur()),
                            ('hblur', openpifpaf.transforms.HorizontalBlur())]:
        for _ in range(2):
            seed += 1
            image, anns, meta = inputs['input'], people(scale), meta_of(inputs['input'])
            u = draws(seed, 1, rand)[0]
            sigma = 5.0 * u if kind == 'blur' else 5.0 * (0.8 + 0.4 * u)
            case = {'name': '{}-{}'.format(kind, seed), 'kind': kind, 'input': 'input',
                    'sigma': sigma, 'anns_in': [], 'valid_area_in': meta['valid_area'].tolist()}
            torch.manual_seed(seed)
            image, anns, meta = transform(image, copy.deepcopy(anns), meta)
            finish(args.out, case, image, [], meta, cases)

    with open(os.path.join(args.out, 'cases.json'), 'w') as f:
        json.dump(cases, f, indent=1)


def finish(out, case, image, anns, meta, cases):
    case['anns_out'] = [{'keypoints': np.asarray(a['keypoints']).tolist(),
                         'bbox': np.asarray(a['bbox']).tolist()} for a in anns]
    case['valid_area_out'] = np.asarray(meta['valid_area']).tolist()
    case['size_out'] = list(image.size)
    np.save(os.path.join(out, case['name'] + '.npy'), np.asarray(image))
    cases.append(case)
    print(case['name'], case.get('angle', case.get('sigma')), image.size)


if __name__ == '__main__':
    main()
