"""Raw Animal-Pose and ApolloCar3D trees and what openpifpaf 0.13.11's conversion scripts make of
them, for the parity tests of `pifpaf convert-animalpose` and `pifpaf convert-apollo`
(crates/pifpaf-cli/tests/it/convert_datasets.rs).

Writes under OUT (default reference/fixtures/convert), about 20 KB:

  animalpose/raw/       the two parts of the download, tiny JPEGs and one XML file per animal:
      two animals in one image (cat and dog folders), `visible_bounds` with coordinates at .5
      (Python's round-half-to-even), one file with `xmax` where `ymin` belongs, keypoints in
      both spellings, one given twice, one not visible, one with a name outside the 20, and a
      decoy `ca10.xml` that `ca1`'s glob must not pick up;
  animalpose/train.txt, val.txt   split lists with `\r` line ends, as openpifpaf's own;
  animalpose/expected/animal_keypoints_20_{train,val}.json
      from plugins/animalpose/scripts/voc_to_coco.py's VocToCoco (run from the source tree,
      its split-list directory pointed at the lists above);
  apollo/raw/           images/, keypoints/<name>/<name>_<car>.txt, ignore_mask/<name>.jpg
      (one mask empty, one with two separate blocks), split/{train,validation}-list.txt;
  apollo/expected/apollo_keypoints_{24,66}_{train,val}.json
      from plugins/apollocar3d/apollo_to_coco.py's ApolloToCoco (OpenCV for the masks).

`info.date_created` is the time of the run; the tests leave it out.

Usage: python reference/convert_fixture.py [OUT] with openpifpaf 0.13.11's source at
OPENPIFPAF_SRC (default /tmp/opp/src; the Animal-Pose script is not part of the installed
package) and openpifpaf 0.13.11, numpy, Pillow and opencv-python installed.
"""

import importlib.util
import json
import os
import shutil
import sys
import tempfile

import numpy as np
from PIL import Image

OUT = sys.argv[1] if len(sys.argv) > 1 else 'reference/fixtures/convert'
SRC = os.environ.get('OPENPIFPAF_SRC', '/tmp/opp/src')


def jpeg(path, width, height, blocks=None):
    """A plain colour image, or with `blocks` a grey mask: white rectangles on black."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if blocks is None:
        image = Image.new('RGB', (width, height), (90, 120, 60))
    else:
        pixels = np.zeros((height, width), dtype=np.uint8)
        for x0, y0, x1, y1 in blocks:
            pixels[y0:y1, x0:x1] = 255
        image = Image.fromarray(pixels)
    image.save(path, quality=95)


def xml(path, bounds, keypoints):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    attributes = ' '.join(f'{k}="{v}"' for k, v in bounds.items())
    rows = '\n'.join(
        f'    <keypoint name="{name}" visible="{visible}" x="{x}" y="{y}" z="0"/>'
        for name, visible, x, y in keypoints)
    with open(path, 'w') as f:
        f.write(f'<annotation>\n  <category>animal</category>\n  <visible_bounds {attributes}/>\n'
                f'  <keypoints>\n{rows}\n  </keypoints>\n</annotation>\n')


def animalpose(out):
    raw = os.path.join(out, 'raw')
    voc = os.path.join(raw, 'TrainVal', 'VOCdevkit', 'VOC2011', 'JPEGImages')
    jpeg(os.path.join(voc, '2007_000175.jpg'), 40, 30)
    jpeg(os.path.join(voc, '2008_000012.jpg'), 50, 20)
    jpeg(os.path.join(raw, 'animalpose_image_part2', 'cat', 'ca1.jpeg'), 30, 32)
    jpeg(os.path.join(raw, 'animalpose_image_part2', 'dog', 'do12.jpeg'), 24, 16)
    part1 = os.path.join(raw, 'PASCAL2011_animal_annotation')
    part2 = os.path.join(raw, 'animalpose_anno2')
    xml(os.path.join(part1, 'cat', '2007_000175_1.xml'),
        dict(xmin='10.5', ymin='11.5', width='20.5', height='7.5'),
        [('L_Eye', 1, '12.0', '13.5'), ('R_Eye', 1, '14.25', '13.0'), ('Nose', 0, '13.0', '15.0'),
         ('TailBase', 1, '30.0', '18.0'), ('L_F_Paw', 1, '11.0', '19.0')])
    xml(os.path.join(part1, 'dog', '2007_000175_2.xml'),
        dict(xmin='2', ymin='3', width='9', height='12'),
        [('Nose', 1, '3.0', '4.0'), ('Withers', 1, '8.0', '9.0'), ('Tail', 1, '10', '14'),
         ('R_B_Paw', 1, '9.5', '14.5')])
    xml(os.path.join(part1, 'horse', '2008_000012_1.xml'),
        dict(xmin='5.5', xmax='6.5', width='30.4', height='12.6'),  # no ymin: xmax stands in
        [('withers', 1, '20', '8'), ('Withers', 1, '21', '9'),  # both spellings: twice
         ('Hoof', 1, '1', '1'), ('L_B_Knee', 1, '25.5', '17.5'), ('R_B_Knee', 0, '1', '2')])
    xml(os.path.join(part2, 'cat', 'ca1.xml'),
        dict(xmin='1', ymin='2', width='28', height='29'),
        [('L_EarBase', 1, '5', '6'), ('R_EarBase', 1, '7', '6'), ('Throat', 1, '6', '12')])
    xml(os.path.join(part2, 'cat', 'ca10.xml'),  # another image's: not ca1's
        dict(xmin='1', ymin='1', width='1', height='1'), [('Nose', 1, '1', '1')])
    xml(os.path.join(part2, 'dog', 'do12_0.xml'),
        dict(xmin='0.5', ymin='1.5', width='22', height='13'),
        [('L_F_Elbow', 1, '3', '4'), ('R_F_Knee', 1, '5', '9'), ('L_B_Paw', 1, '20', '14')])
    with open(os.path.join(out, 'train.txt'), 'w', newline='') as f:
        f.write('2007_000175.jpg\rca1.jpeg')
    with open(os.path.join(out, 'val.txt'), 'w', newline='') as f:
        f.write('2008_000012.jpg\rdo12.jpeg\r')

    script = os.path.join(SRC, 'openpifpaf', 'plugins', 'animalpose', 'scripts', 'voc_to_coco.py')
    spec = importlib.util.spec_from_file_location('voc_to_coco', script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.VocToCoco.dir_splits = out
    with tempfile.TemporaryDirectory() as tmp:
        args = type('Args', (), {'sample': False})()
        module.VocToCoco(raw, tmp, args).process()
        save_expected(os.path.join(tmp, 'annotations'), os.path.join(out, 'expected'))


def car(path, rows):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'w') as f:
        f.write(''.join(f'{n}\t{x}\t{y}\n' for n, x, y in rows))


def apollo(out):
    raw = os.path.join(out, 'raw')
    train, val = '171206_034636094_Camera_5', '180114_025407830_Camera_6'
    jpeg(os.path.join(raw, 'images', train + '.jpg'), 64, 48)
    jpeg(os.path.join(raw, 'images', val + '.jpg'), 80, 60)
    kps = os.path.join(raw, 'keypoints')
    # the box is enlarged past the image's left and top edges (clipped to 0)
    car(os.path.join(kps, train, train + '_0.txt'),
        [(49, 2.5, 3.0), (8, 30.25, 20.0), (57, 12.0, 40.0), (1, 25.0, 10.0)])
    # ... and past its right and bottom edges; 2 and 3 are not among the 24
    car(os.path.join(kps, train, train + '_3.txt'),
        [(0, 40.0, 30.0), (2, 62.0, 46.0), (3, 50.0, 35.0), (65, 41.0, 44.5)])
    # a number twice: the last row wins, both count
    car(os.path.join(kps, val, val + '_12.txt'),
        [(9, 10.0, 10.0), (9, 11.0, 12.0), (48, 30.0, 25.0), (20, 20.0, 15.5)])
    jpeg(os.path.join(raw, 'ignore_mask', train + '.jpg'), 64, 48, blocks=[])
    jpeg(os.path.join(raw, 'ignore_mask', val + '.jpg'), 80, 60,
         blocks=[(4, 4, 16, 14), (50, 30, 70, 52)])
    os.makedirs(os.path.join(raw, 'split'), exist_ok=True)
    with open(os.path.join(raw, 'split', 'train-list.txt'), 'w') as f:
        f.write(train + '.jpg\n')
    with open(os.path.join(raw, 'split', 'validation-list.txt'), 'w') as f:
        f.write(val + '.jpg\n')

    from openpifpaf.plugins.apollocar3d.apollo_to_coco import ApolloToCoco  # pylint: disable=import-outside-toplevel
    with tempfile.TemporaryDirectory() as tmp:
        ApolloToCoco(raw, tmp).process()
        save_expected(os.path.join(tmp, 'annotations'), os.path.join(out, 'expected'))


def save_expected(src, dst):
    os.makedirs(dst, exist_ok=True)
    for name in sorted(os.listdir(src)):
        with open(os.path.join(src, name)) as f:
            data = json.load(f)
        del data['info']['date_created']
        with open(os.path.join(dst, name), 'w') as f:
            json.dump(data, f, indent=1)
            f.write('\n')


def main():
    shutil.rmtree(OUT, ignore_errors=True)
    animalpose(os.path.join(OUT, 'animalpose'))
    apollo(os.path.join(OUT, 'apollo'))


if __name__ == '__main__':
    main()
