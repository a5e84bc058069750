#!/usr/bin/env bash
# Decoder speed, pifpaf vs openpifpaf 0.13.11, on the same fixture fields in one run:
# per image the fastest of 5 decodes, single-threaded; both sides run ROUNDS times (default 3),
# alternating, and the fastest median of each counts (the machines are noisy); prints both
# medians and the ratio.
#
#   [REF_ENV=DIR] [ROUNDS=3] [PIFPAF=BINARY] reference/bench_decoder.sh [CASE_DIR...]
# REF_ENV: the reference environment (../shared/reference/setup.sh; default
# ~/.cache/pifpaf-reference); CASE_DIRs default to every case of the decoder fixtures
# (../shared/reference/fixtures/decoder/*/ and reference/fixtures/decoder-dense/*/ are not
# included: the Python side builds the sparse decoder).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
ref_env=${REF_ENV:-$HOME/.cache/pifpaf-reference}
[ -x "$ref_env/bin/python" ] || { echo "no reference environment at $ref_env (see ../shared/reference/setup.sh)" >&2; exit 1; }
cases=("$@")
[ ${#cases[@]} -gt 0 ] || cases=("$root"/../shared/reference/fixtures/decoder/*/)
. "$here/pifpaf_binary.sh"
ours=""
theirs=""
for _ in $(seq "${ROUNDS:-3}"); do
    ours+=$(RAYON_NUM_THREADS=1 "$pifpaf" bench decoder --json "${cases[@]}")$'\n'
    theirs+=$(OMP_NUM_THREADS=1 "$ref_env/bin/python" "$here/bench_decoder.py" "${cases[@]}")$'\n'
done
python3 - "$ours" "$theirs" <<'PY'
import json, os, sys
def fastest(text):
    best = {}
    for line in text.splitlines():
        if line.strip():
            r = json.loads(line)
            name = os.path.basename(os.path.normpath(r['case']))
            if name not in best or r['median_ms'] < best[name]['median_ms']:
                best[name] = r
    return best
ours, theirs = fastest(sys.argv[1]), fastest(sys.argv[2])
print(f"{'case':<24} {'images':>6} {'pifpaf ms':>10} {'openpifpaf ms':>14} {'speed-up':>9}")
for name, o in ours.items():
    t = theirs[name]
    print(f"{name:<24} {o['images']:>6} {o['median_ms']:>10.3f} {t['median_ms']:>14.3f} {t['median_ms'] / o['median_ms']:>8.1f}x")
PY
