#!/usr/bin/env bash
# The GPU check, in one command on a GPU machine, from what reference/gpu_prepare.sh put in .gpu/
# (a `pifpaf` built with --features vulkan, the zeroed networks, images, the Vulkan loader;
# with the device tool: carry [".gpu"], command `bash reference/gpu_check.sh`):
#
#   - the devices pifpaf finds;
#   - network parity on the GPU: ShuffleNetV2K16 and ResNet50 (openpifpaf's modules with seeded
#     weights, cocokp heads) on DEVICE against the float64 heads of the same weights, next to
#     pifpaf on the CPU and PyTorch on TORCH_DEVICE (all within 1e-3 is the goal);
#   - forward time per image at 481x641, batch 1 and 8, pifpaf on DEVICE next to PyTorch eager
#     on TORCH_DEVICE (TorchScript traces of the same modules and weights), fields copied to the
#     host on both sides;
#   - a ShuffleNetV2K16 training step at batch 8, 385x385, next to PyTorch's;
#   - `pifpaf predict` end to end on the carried images, in images per second;
#   - peak GPU memory of every process (nvidia-smi), and PyTorch's own count.
#
# Results: $OUT/gpu_check.jsonl (one JSON line per measurement) and $OUT/gpu_check.md (the table).
#
#   [DEVICE=vulkan] [TORCH_DEVICE=cuda] [NETS="shufflenetv2k16 resnet50"] reference/gpu_check.sh
#
# Here, without a GPU: DEVICE=vulkan TORCH_DEVICE=cpu PYTHON=$REF_ENV/bin/python on lavapipe
# runs the same steps (slowly; SMALL=1 shrinks the inputs), which is how the script is tested.
set -uo pipefail
cd "$(dirname "$0")/.."
G=${GPU_DIR:-.gpu}
OUT=${OUT:-/tmp/gpu-check-out}
DEVICE=${DEVICE:-vulkan}
TORCH_DEVICE=${TORCH_DEVICE:-cuda}
PYTHON=${PYTHON:-python3}
NETS=${NETS:-shufflenetv2k16 resnet50}
mkdir -p "$OUT"
W=$(mktemp -d)
RESULTS=$OUT/gpu_check.jsonl
: >"$RESULTS"
log() { echo "== $*" >&2; }
if [ -n "${SMALL:-}" ]; then
    EVAL="1x129x161 2x129x161"
    TRAIN=2x97x97
    PREDICT_LONG_EDGE=161
else
    EVAL="1x481x641 8x481x641"
    TRAIN=8x385x385
    PREDICT_LONG_EDGE=641
fi
PARITY=${EVAL%% *}

# the Vulkan loader, where the machine lacks it; the NVIDIA driver's Vulkan ICD
if ! ldconfig -p | grep libvulkan.so.1 >/dev/null; then
    for f in "$G"/gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json; do
    if [ -z "${VK_ICD_FILENAMES:-}${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ]; then export VK_DRIVER_FILES=$icd; fi
done
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$W}
P=$W/pifpaf
gunzip -c "$G/pifpaf.gz" >"$P" && chmod +x "$P" || exit 1

# peak GPU memory per process: nvidia-smi every 50 ms, where there is one
SAMPLER=
if command -v nvidia-smi >/dev/null; then
    nvidia-smi -L >"$OUT/gpu.txt" 2>&1
    nvidia-smi --query-compute-apps=pid,used_memory --format=csv,noheader,nounits -lms 50 >"$W/memory.csv" 2>/dev/null &
    SAMPLER=$!
fi
peak() { # the largest memory nvidia-smi saw for process $1, in MiB
    [ -f "$W/memory.csv" ] && awk -F', *' -v pid="$1" '$1 == pid && $2 > m { m = $2 } END { print m + 0 }' "$W/memory.csv" || echo 0
}
# runs a command (of check $1) that prints one JSON line, adds the process's peak GPU memory as
# gpu_mib, and appends it to the results
measure() {
    local check=$1
    shift
    "$@" >"$W/line.json" 2>"$W/err.txt" &
    local pid=$!
    wait $pid
    local rc=$?
    sleep 0.2
    if [ $rc -ne 0 ]; then
        echo "{\"error\": $(printf '%s' "$* :: $(tail -c 600 "$W/err.txt")" | "$PYTHON" -c 'import json,sys; print(json.dumps(sys.stdin.read()))')}" >>"$RESULTS"
        return
    fi
    "$PYTHON" - "$W/line.json" "$(peak $pid)" "$check" "$@" >>"$RESULTS" <<'PY'
import json, sys
line = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
line.setdefault('check', sys.argv[3])
line.setdefault('side', 'pifpaf')
line.setdefault('net', next((a.split('/')[-1].split('.')[0] for a in sys.argv[4:] if a.endswith('.safetensors')), None))
line['gpu_mib'] = float(sys.argv[2]) or None
print(json.dumps(line))
PY
}

log "devices"
"$P" devices --json | tee "$OUT/devices.jsonl"
log "networks"
for f in "$G"/nets/*.gz; do gunzip -c "$f" >"$W/$(basename "${f%.gz}")"; done
"$PYTHON" reference/gpu_check.py fill "$W" || exit 1
for net in $NETS; do
    ck=$W/$net.safetensors
    log "$net: parity at $PARITY"
    "$PYTHON" reference/gpu_check.py reference "$W" "$net" "$PARITY" "$TORCH_DEVICE"
    for side in "$DEVICE" cpu; do
        "$P" fields --device "$side" --checkpoint "$ck" --input "$W/$net.input.npy" --output "$W/$net.$side.npz" --quiet &&
            "$PYTHON" reference/gpu_check.py compare "$W" "$net" "$W/$net.$side.npz" "pifpaf $side" >>"$RESULTS"
    done
    "$PYTHON" reference/gpu_check.py compare "$W" "$net" "$W/$net.torch.npz" "pytorch $TORCH_DEVICE" >>"$RESULTS"
    for shape in $EVAL; do
        n=${shape%%x*}
        size=${shape#*x}
        log "$net: forward $shape"
        measure forward "$P" bench forward --device "$DEVICE" --checkpoint "$ck" --size "$size" --batch-size "$n" --json --quiet
        measure forward "$PYTHON" reference/gpu_check.py forward "$W" "$net" "$shape" "$TORCH_DEVICE"
    done
done
net=shufflenetv2k16
log "$net: training step $TRAIN"
n=${TRAIN%%x*}
measure train-step "$P" bench train-step --device "$DEVICE" --checkpoint "$W/$net.safetensors" --batch-size "$n" --size "${TRAIN#*x}" --json --quiet
measure train-step "$PYTHON" reference/gpu_check.py train "$W" "$net" "$TRAIN" "$TORCH_DEVICE"

log "predict"
images=("$G"/images/*.jpg)
for batch in 1 8; do
    start=$(date +%s.%N)
    "$P" predict --device "$DEVICE" --checkpoint "$W/$net.safetensors" --long-edge "$PREDICT_LONG_EDGE" \
        --batch-size "$batch" --json-output "$W" --quiet "${images[@]}" &
    pid=$!
    wait $pid && rc=0 || rc=$?
    end=$(date +%s.%N)
    "$PYTHON" - "$RESULTS" "$start" "$end" "${#images[@]}" "$batch" "$PREDICT_LONG_EDGE" "$rc" "$(peak $pid)" "$net" >>"$RESULTS" <<'PY'
import json, sys
results, start, end, n, batch, edge, rc, mib, net = sys.argv[1:]
rows = [json.loads(l) for l in open(results) if l.startswith('{')]
# PyTorch's forward alone at batch 1 of the same network, for the images-per-second goal
forward = [r for r in rows if r.get('check') == 'forward' and r.get('side') == 'pytorch' and r.get('net') == net]
per_image = min((r['per_image_ms'] for r in forward), default=None)
print(json.dumps({'check': 'predict', 'net': net, 'images': int(n), 'rc': int(rc),
                  'flags': f'--long-edge {edge} --batch-size {batch}', 'seconds': float(end) - float(start),
                  'images_per_s': int(n) / (float(end) - float(start)), 'gpu_mib': float(mib) or None,
                  'pytorch_forward_images_per_s': 1e3 / per_image if per_image else None}))
PY
done
[ -n "$SAMPLER" ] && kill "$SAMPLER" 2>/dev/null
"$PYTHON" reference/gpu_check.py table "$RESULTS" | tee "$OUT/gpu_check.md"
grep -h '"error"' "$RESULTS" >&2 && exit 1
exit 0
