#!/usr/bin/env bash
# End to end, one run: `pifpaf predict` (release build) vs `python -m openpifpaf.predict`
# (openpifpaf 0.13.11, CPU) on the same images and checkpoint, 2 threads each, wall time of the
# whole command (start-up and checkpoint loading included), and the peak memory of each
# (reference/peak_rss.py: the largest process's peak resident set, and the process tree's);
# prints both and the ratios.
#
#   [REF_ENV=DIR] [PIFPAF=BINARY] reference/bench_predict.sh [CHECKPOINT] [IMAGE...]
# CHECKPOINT defaults to the shufflenetv2k16 network fixture, the images to the first 20 of
# ../shared/data/coco-mini/val2017.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
ref_env=${REF_ENV:-$HOME/.cache/pifpaf-reference}
[ -x "$ref_env/bin/python" ] || { echo "no reference environment at $ref_env (see ../shared/reference/setup.sh)" >&2; exit 1; }
checkpoint=${1:-$root/../shared/reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl}
shift || true
images=("$@")
[ ${#images[@]} -gt 0 ] || mapfile -t images < <(ls "$root"/../shared/data/coco-mini/val2017/*.jpg | head -20)
. "$here/pifpaf_binary.sh"
out=$(mktemp -d)
start=$(date +%s.%N)
RAYON_NUM_THREADS=2 "$here/peak_rss.py" "$out/ours.rss" "$pifpaf" predict --quiet --checkpoint "$checkpoint" --json-output "$out" "${images[@]}"
mid=$(date +%s.%N)
mkdir -p "$out/ref"
OMP_NUM_THREADS=2 "$here/peak_rss.py" "$out/theirs.rss" "$ref_env/bin/python" -m openpifpaf.predict --disable-cuda --checkpoint "$checkpoint" \
    --json-output "$out/ref/" "${images[@]}" >/dev/null 2>&1
end=$(date +%s.%N)
python3 -c "
ours, theirs = $mid - $start, $end - $mid
print(f'{len(\"${images[*]}\".split())} images: pifpaf predict {ours:.2f} s, openpifpaf.predict {theirs:.2f} s, ratio {theirs / ours:.2f}x')
(ours_one, ours_tree), (theirs_one, theirs_tree) = ([float(v) for v in open(f).read().split()] for f in ('$out/ours.rss', '$out/theirs.rss'))
print(f'peak RSS, largest process: pifpaf predict {ours_one:.0f} MiB, openpifpaf.predict {theirs_one:.0f} MiB, '
      f'pifpaf uses {ours_one / theirs_one:.2f}x openpifpaf\'s memory (process trees: {ours_tree:.0f} and {theirs_tree:.0f} MiB)')
"
rm -rf "$out"
