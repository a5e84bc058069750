#!/usr/bin/env bash
# Makes the network fixtures that are too large for git (ResNet50, ShuffleNetV2K30, and the
# tracking networks tresnet50, tshufflenetv2k30) with the reference environment, into
# .fixtures/network/<basenet>/ (ignored by git), where crates/pifpaf-nn/tests/it/network_parity.rs
# finds them, with their float64 outputs: single-image networks on one image, tracking networks
# (a `t` first) as a two-frame sequence of PoseTrack 2018 heads (network_fixture.py --dataset
# posetrack2018).
#
#   REF_ENV=/root/.cache/pifpaf-reference reference/network_fixtures.sh [BASENET...]
set -euo pipefail
cd "$(dirname "$0")/.."
: "${REF_ENV:?set REF_ENV to the reference environment (../shared/reference/setup.sh DIR)}"
SHARED=../shared
[ $# -gt 0 ] || set -- resnet50 shufflenetv2k30
for basenet in "$@"; do
    case "$basenet" in t*) dataset=posetrack2018 ;; *) dataset=cocokp ;; esac
    "$REF_ENV/bin/python" "$SHARED/reference/network_fixture.py" --basenet "$basenet" \
        --dataset "$dataset" --images "$SHARED/data/coco-mini/val2017" \
        --image "$SHARED/data/samples/000000081988.jpg" --out ".fixtures/network/$basenet"
    "$REF_ENV/bin/python" reference/network_f64.py ".fixtures/network/$basenet" "$basenet"
done
