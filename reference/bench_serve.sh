#!/usr/bin/env bash
# `pifpaf serve` under load, one run, loopback only: sequential `pifpaf predict` on the images
# (the network loaded once, images one after the other) against the server answering the same
# images from N concurrent clients (`pifpaf bench serve`), the throughput ratio printed; then
# a soak of SOAK_S seconds with the server's RSS sampled every second (goal: flat) and every
# response counted (goal: no errors, nothing lost). Needs no reference environment.
#
#   [CLIENTS=4] [REQUESTS=80] [SOAK_S=180] [LONG_EDGE=321] [PIFPAF=BINARY] reference/bench_serve.sh [CHECKPOINT] [IMAGE...]
# CHECKPOINT defaults to the shufflenetv2k16 network fixture, the images to the first 20 of
# ../shared/data/coco-mini/val2017; the binary to the release build (built here).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
checkpoint=${1:-$root/../shared/reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl}
shift || true
images=("$@")
[ ${#images[@]} -gt 0 ] || mapfile -t images < <(ls "$root"/../shared/data/coco-mini/val2017/*.jpg | head -20)
clients=${CLIENTS:-4}
requests=${REQUESTS:-80}
soak=${SOAK_S:-180}
long_edge=${LONG_EDGE:-321}
. "$here/pifpaf_binary.sh"
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-2}

# sequential: the images once over (warm-up), then timed, one image at a time
all=()
while [ ${#all[@]} -lt "$requests" ]; do all+=("${images[@]}"); done
all=("${all[@]:0:$requests}")
"$pifpaf" predict --quiet --checkpoint "$checkpoint" --long-edge "$long_edge" "${images[0]}" >/dev/null
start=$(date +%s.%N)
"$pifpaf" predict --quiet --checkpoint "$checkpoint" --long-edge "$long_edge" "${all[@]}" >/dev/null
end=$(date +%s.%N)

log=$(mktemp)
"$pifpaf" serve --checkpoint "$checkpoint" --long-edge "$long_edge" --port 0 --queue-size 256 2>"$log" &
server=$!
trap 'kill $server 2>/dev/null || true; rm -f "$log"' EXIT
until grep -q 'listening on' "$log"; do sleep 0.2; done
url="$(grep -o 'http://[0-9.:]*' "$log")/v1/predict"
"$pifpaf" bench serve --url "$url" --clients 1 --requests "${#images[@]}" "${images[@]}" >/dev/null
echo "== $clients clients, $requests requests"
summary=$("$pifpaf" bench serve --url "$url" --clients "$clients" --requests "$requests" "${images[@]}" | tee /dev/stderr | tail -1)
python3 -c "
import json
s = json.loads('''$summary''')
sequential = $requests / ($end - $start)
print(f'sequential pifpaf predict {sequential:.2f} images/s, pifpaf serve with $clients clients {s[\"images_per_second\"]:.2f} images/s: ratio {s[\"images_per_second\"] / sequential:.2f}x')
"
echo "== soak: $clients clients for $soak s"
"$pifpaf" bench serve --url "$url" --clients "$clients" --requests 100000000 --duration-s "$soak" --pid "$server" "${images[@]}" | head -4
kill -TERM $server
wait $server
