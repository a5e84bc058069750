//! Every fuzz target's corpus (`fuzz/corpus/<target>/`: seeds from the fixtures, minimized, and
//! each input a long fuzzing run found to crash, hang or exhaust memory, fixed since) replayed
//! through the target's body (`fuzz/targets.rs`), uninstrumented: each returns, none panics.

#[path = "../../../../fuzz/targets.rs"]
mod targets;

use std::path::Path;

#[test]
fn every_fuzz_corpus_replays_without_a_panic() {
    let corpora = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus");
    for (name, target) in targets::TARGETS {
        let dir = corpora.join(name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|entry| entry.unwrap().path())
            .collect();
        inputs.sort();
        assert!(!inputs.is_empty(), "{name}: an empty corpus");
        for input in &inputs {
            target(input);
        }
    }
}
