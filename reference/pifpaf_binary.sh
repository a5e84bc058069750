# Sourced by the bench scripts, with `root` set to the repository: sets `pifpaf` to the binary
# to measure, $PIFPAF where it is set (a build made elsewhere, e.g. target/debug/pifpaf), else
# the release build, built here with the cargo features in $FEATURES.
if [ -n "${PIFPAF:-}" ]; then
    pifpaf=$PIFPAF
else
    cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p pifpaf-cli ${FEATURES:+--features "$FEATURES"}
    pifpaf=$root/target/release/pifpaf
fi
