#!/usr/bin/env bash
# Network forward speed, pifpaf (default build: burn flex, BatchNorm folded) vs PyTorch eager
# (openpifpaf 0.13.11's model), same checkpoint and input, 2 threads each, in one run: both
# sides ROUNDS times (default 3), alternating; the fastest median of each counts. Prints both
# and the ratio (PyTorch time / pifpaf time: above 1 means pifpaf is faster).
#
#   [REF_ENV=DIR] [ROUNDS=3] [PIFPAF=BINARY] reference/bench_forward.sh CHECKPOINT (--input X.npy | --size 481x641)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
ref_env=${REF_ENV:-$HOME/.cache/pifpaf-reference}
[ -x "$ref_env/bin/python" ] || { echo "no reference environment at $ref_env (see ../shared/reference/setup.sh)" >&2; exit 1; }
checkpoint=$1
shift
. "$here/pifpaf_binary.sh"
ours=""
theirs=""
for _ in $(seq "${ROUNDS:-3}"); do
    ours+=$(RAYON_NUM_THREADS=2 "$pifpaf" bench forward --checkpoint "$checkpoint" --json "$@")$'\n'
    theirs+=$("$ref_env/bin/python" "$here/bench_forward.py" --checkpoint "$checkpoint" --threads 2 "$@" 2>/dev/null)$'\n'
done
python3 - "$ours" "$theirs" <<'PY'
import json, sys
def fastest(text):
    return min((json.loads(l) for l in text.splitlines() if l.strip()), key=lambda r: r['median_ms'])
o, t = fastest(sys.argv[1]), fastest(sys.argv[2])
print(f"input {o['input']}: pifpaf {o['median_ms']:.1f} ms, PyTorch eager {t['median_ms']:.1f} ms, ratio {t['median_ms'] / o['median_ms']:.2f}x")
PY
