#!/usr/bin/env bash
# Prepares .gpu/ (ignored by git) for reference/gpu_check.sh on a GPU machine, which has no
# Rust, no openpifpaf and no network, and takes at most 64 MiB along:
#   .gpu/pifpaf.gz   a release build with --features vulkan (stripped, gzipped: ~18 MB)
#   .gpu/nets/       ShuffleNetV2K16 and ResNet50 with cocokp heads, zeroed and gzipped: pifpaf's
#                    safetensors and TorchScript traces of openpifpaf 0.13.11's modules
#                    (reference/gpu_export.py), which gpu_check.py fills with seeded weights
#   .gpu/images/     coco-mini val images and the repository's example, for `predict`
#   .gpu/gl/         the Vulkan loader's Debian package, for a machine without one
# Then, with the device tool: run `bash reference/gpu_check.sh` with carry [".gpu"].
#
#   [REF_ENV=DIR] [SMALL=1] reference/gpu_prepare.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ref_env=${REF_ENV:-$HOME/.cache/pifpaf-reference}
[ -x "$ref_env/bin/python" ] || { echo "no reference environment at $ref_env (see ../shared/reference/setup.sh)" >&2; exit 1; }
G=${GPU_DIR:-.gpu}
grep -qsx "/$G/" .git/info/exclude || echo "/$G/" >>.git/info/exclude
rm -rf "$G"
mkdir -p "$G/nets" "$G/images" "$G/gl"
cargo build --release --quiet -p pifpaf-cli --features vulkan --target-dir target/vulkan
strip -o "$G/pifpaf" target/vulkan/release/pifpaf
if [ -n "${SMALL:-}" ]; then
    shapes=(--eval 1x129x161 --eval 2x129x161 --train 2x97x97)
else
    shapes=(--eval 1x481x641 --eval 8x481x641 --train 8x385x385)
fi
W=$(mktemp -d)
"$ref_env/bin/python" reference/gpu_export.py --out "$W" "${shapes[@]}"
for net in shufflenetv2k16 resnet50; do
    "$G/pifpaf" convert --device cpu --checkpoint "$W/$net.pkl" --output "$W/$net.safetensors" --quiet
    gzip -9 -c "$W/$net.safetensors" >"$G/nets/$net.safetensors.gz"
    for pt in "$W/${net}"_*.pt; do gzip -9 -c "$pt" >"$G/nets/$(basename "$pt").gz"; done
done
cp examples/000000081988.jpg "$G/images/"
mapfile -t val < <(find ../shared/data/coco-mini/val2017 -name '*.jpg' | sort)
cp "${val[@]:0:23}" "$G/images/"
(cd "$G/gl" && apt-get download libvulkan1 >/dev/null)
gzip -9 "$G/pifpaf"
rm -rf "$W"
du -sh "$G" "$G"/*
