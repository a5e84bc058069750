#!/usr/bin/env bash
# Online tracking, one run: `pifpaf video` (release build) vs `python -m openpifpaf.video`
# (openpifpaf 0.13.11, CPU) on the same video and tracking checkpoint, 2 threads each, the TCAF
# decoder on both sides (`--decoder trackingpose:0` for openpifpaf); wall time of the whole
# command (start-up and checkpoint loading included), frames per second and the ratio.
#
#   [REF_ENV=DIR] [PIFPAF=BINARY] reference/bench_video.sh [CHECKPOINT] [FRAMES]
# CHECKPOINT defaults to the tshufflenetv2k16 network fixture (random weights: the network's
# time is that of the published one, the decoder's is not), FRAMES to 30: a pan over a
# coco-mini image, encoded with ffmpeg at long edge 641.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
ref_env=${REF_ENV:-$HOME/.cache/pifpaf-reference}
[ -x "$ref_env/bin/python" ] || { echo "no reference environment at $ref_env (see ../shared/reference/setup.sh)" >&2; exit 1; }
# openpifpaf.video reads videos with OpenCV: installed beside the reference environment, not in
# it, and on the path of this run only. (In it, openpifpaf's Predictor would rescale with OpenCV
# instead of Pillow in every other script, and the detector fixture's poses would be lost.)
opencv=${OPENCV_DIR:-$ref_env-opencv}
[ -d "$opencv/cv2" ] || "$ref_env/bin/pip" install -q --no-deps --target "$opencv" "opencv-python-headless<4.9"
checkpoint=${1:-$root/../shared/reference/fixtures/network/tshufflenetv2k16/tshufflenetv2k16.pkl}
frames=${2:-30}
. "$here/pifpaf_binary.sh"
out=$(mktemp -d)
image=$root/../shared/data/coco-mini/val2017/000000081988.jpg
if [ ! -f "$image" ]; then
    val=("$root"/../shared/data/coco-mini/val2017/*.jpg)
    image=${val[0]}
fi
# a camera pan: a 641x427 window moving 3 px a frame
ffmpeg -v error -y -loop 1 -i "$image" -frames:v "$frames" -r 10 \
    -vf "scale=-2:560,crop=641:427:'min(t*30,in_w-641)':0" -c:v libx264 -crf 18 -pix_fmt yuv420p "$out/pan.mp4"
start=$(date +%s.%N)
RAYON_NUM_THREADS=2 "$pifpaf" video --quiet --source "$out/pan.mp4" --checkpoint "$checkpoint" \
    --decoder trackingpose --json-output "$out/pifpaf.jsonl"
mid=$(date +%s.%N)
OMP_NUM_THREADS=2 PYTHONPATH="$opencv" "$ref_env/bin/python" -m openpifpaf.video --disable-cuda --source "$out/pan.mp4" \
    --checkpoint "$checkpoint" --decoder trackingpose:0 --json-output "$out/openpifpaf.jsonl" >/dev/null 2>&1
end=$(date +%s.%N)
python3 -c "
ours, theirs = $mid - $start, $end - $mid
n = $frames
print(f'{n} frames: pifpaf video {ours:.2f} s ({n / ours:.2f} fps), openpifpaf.video {theirs:.2f} s ({n / theirs:.2f} fps), ratio {theirs / ours:.2f}x')
"
rm -rf "$out"
