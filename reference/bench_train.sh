#!/usr/bin/env bash
# Training step time, pifpaf against openpifpaf 0.13.11 in one run, on the same coco-mini train
# images with the same recipe (ShuffleNetV2K16 from scratch, CocoKp augmentations, upsample 2,
# SGD Nesterov, CPU), then pifpaf's learning run: shufflenetv2k-mini from scratch on those
# images until it detects them, scored with `pifpaf eval` (openpifpaf's evaluation protocol on
# those images, with --batch-size 2, i.e. square padding to the edge, the training geometry).
#
#   REF=/path/to/reference-env reference/bench_train.sh
#
# Environment: REF (setup.sh's directory), SHARED (../shared), STEPS (timed steps, 8), BATCH (4),
# EDGE (square edge, 321), IMAGES (how many images, 4), EPOCHS (learning-run epochs, 1000),
# PIFPAF (the binary; default target/release/pifpaf, built here), WORK (a folder to keep the
# subset, logs, checkpoints and predictions in; default a temporary one, removed at the end).
set -euo pipefail
cd "$(dirname "$0")/.."
REF=${REF:-/root/.cache/pifpaf-reference}
SHARED=${SHARED:-../shared}
STEPS=${STEPS:-8}
BATCH=${BATCH:-4}
EDGE=${EDGE:-321}
IMAGES=${IMAGES:-4}
EPOCHS=${EPOCHS:-1000}
root=$PWD
. reference/pifpaf_binary.sh
if [ -n "${WORK:-}" ]; then mkdir -p "$WORK"; else WORK=$(mktemp -d); trap 'rm -rf "$WORK"' EXIT; fi
TRAIN_DIR=$SHARED/data/coco-mini/train2017

# the first IMAGES train images whose people (at most two) all have 8 or more keypoints
"$REF/bin/python" - "$SHARED/data/coco-mini/annotations/person_keypoints_train2017.json" "$WORK/subset.json" "$IMAGES" <<'PY'
import json, sys
coco = json.load(open(sys.argv[1]))
keep = []
for image in coco['images']:
    people = [a for a in coco['annotations'] if a['image_id'] == image['id'] and not a['iscrowd']]
    if people and len(people) <= 2 and all(a['num_keypoints'] >= 8 for a in people) and len(keep) < int(sys.argv[3]):
        keep.append(image['id'])
coco['images'] = [i for i in coco['images'] if i['id'] in keep]
coco['annotations'] = [a for a in coco['annotations'] if a['image_id'] in keep]
json.dump(coco, open(sys.argv[2], 'w'))
print('images', keep)
PY

COMMON="--cocokp-train-annotations $WORK/subset.json --cocokp-train-image-dir $TRAIN_DIR \
  --cocokp-square-edge $EDGE --cocokp-upsample 2 --batch-size $BATCH --lr 0.0003 --momentum 0.95 \
  --clip-grad-value 10 --epochs $(( (STEPS * BATCH + IMAGES - 1) / IMAGES ))"
echo "== openpifpaf: shufflenetv2k16, $STEPS steps of $BATCH images at $EDGE px"
reference/peak_rss.py "$WORK/openpifpaf.rss" "$REF/bin/python" -m openpifpaf.train --dataset cocokp $COMMON --basenet shufflenetv2k16 \
  --cocokp-val-annotations "$WORK/subset.json" --cocokp-val-image-dir "$TRAIN_DIR" --val-batches 1 \
  --loader-workers 2 --disable-cuda -o "$WORK/openpifpaf.pkl" > "$WORK/openpifpaf.out" 2>&1 \
  || { tail -20 "$WORK/openpifpaf.out"; exit 1; }
echo "== pifpaf: the same"
reference/peak_rss.py "$WORK/pifpaf.rss" "$pifpaf" train $COMMON --basenet shufflenetv2k16 --out "$WORK/pifpaf.pt" --quiet

"$REF/bin/python" - "$WORK/openpifpaf.pkl.log" "$WORK/pifpaf.pt.log" "$STEPS" "$WORK/openpifpaf.rss" "$WORK/pifpaf.rss" <<'PY'
import json, statistics, sys
def step_times(path):
    times = []
    for line in open(path):
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        entry = entry.get('message', entry) if isinstance(entry.get('message'), dict) else entry
        if entry.get('type') == 'train':
            times.append(entry['time'])
    return times[1:int(sys.argv[3])]  # the first step warms up
ref, ours = step_times(sys.argv[1]), step_times(sys.argv[2])
print(f'median step: openpifpaf {statistics.median(ref):.3f} s ({len(ref)} steps), '
      f'pifpaf {statistics.median(ours):.3f} s ({len(ours)} steps), '
      f'pifpaf takes {statistics.median(ours) / statistics.median(ref):.2f}x openpifpaf\'s time')
(ref_one, ref_tree), (ours_one, ours_tree) = ([float(v) for v in open(f).read().split()] for f in sys.argv[4:6])
print(f'peak RSS, largest process: openpifpaf.train {ref_one:.0f} MiB, pifpaf train {ours_one:.0f} MiB, '
      f'pifpaf uses {ours_one / ref_one:.2f}x openpifpaf\'s memory; whole process trees (openpifpaf\'s '
      f'data-loader workers, shared pages counted in each): {ref_tree:.0f} and {ours_tree:.0f} MiB')
PY

echo "== pifpaf learning run: shufflenetv2k-mini from scratch, $EPOCHS epochs on $IMAGES images"
start=$(date +%s)
"$pifpaf" train --cocokp-train-annotations "$WORK/subset.json" --cocokp-train-image-dir "$TRAIN_DIR" \
  --cocokp-square-edge "$EDGE" --cocokp-upsample 2 --batch-size "$IMAGES" --cocokp-no-augmentation \
  --basenet shufflenetv2k-mini --adam --lr 0.001 --lr-warm-up-epochs 5 \
  --lr-decay $(( EPOCHS * 7 / 10 )) --lr-decay-epochs $(( EPOCHS / 10 )) \
  --epochs "$EPOCHS" --out "$WORK/mini.pt" --quiet
echo "trained in $(( $(date +%s) - start )) s"
# scored as openpifpaf's evaluation scores (`pifpaf eval`: its eval preprocessing, the rescale
# the training used, not the predictor's Pillow resize, which a network fitted to four images
# does not carry over to), square padding to the edge as in training
"$pifpaf" eval --dataset cocokp --checkpoint "$WORK/mini.pt" --val-annotations "$WORK/subset.json" \
  --val-image-dir "$TRAIN_DIR" --eval-long-edge "$EDGE" --batch-size 2 -o "$WORK/mini.eval" --quiet
