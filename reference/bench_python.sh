#!/usr/bin/env bash
# pifpaf_rs vs openpifpaf 0.13.11 in one Python process (reference/bench_python.py): the wheel
# built (maturin, release: what `pip install` builds), installed into the reference environment, and
# both sides timed on the same images, checkpoint and fields; prints the ratios and the parity of
# an openpifpaf program run with `import pifpaf_rs as openpifpaf`.
#
#   [REF_ENV=DIR] reference/bench_python.sh [--images N] [--rounds R] [--checkpoint C]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
ref_env=${REF_ENV:-$HOME/.cache/pifpaf-reference}
[ -x "$ref_env/bin/python" ] || { echo "no reference environment at $ref_env (see ../shared/reference/setup.sh)" >&2; exit 1; }
"$ref_env/bin/pip" install -q "maturin>=1.9.4,<2"
wheels=$(mktemp -d)
"$ref_env/bin/maturin" build --release --quiet -m "$root/crates/pifpaf-py/Cargo.toml" -o "$wheels"
"$ref_env/bin/pip" install -q --force-reinstall --no-deps "$wheels"/pifpaf_rs-*.whl
OMP_NUM_THREADS=2 RAYON_NUM_THREADS=2 "$ref_env/bin/python" "$here/bench_python.py" "$@"
rm -rf "$wheels"
