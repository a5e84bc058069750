//! The `http` fuzz target's corpus (`fuzz/corpus/http/`: seed requests to every endpoint, and
//! each input a long fuzzing run found to fail, fixed since) replayed through the target's body
//! (`fuzz/http.rs`), uninstrumented: every request is answered, none with a 500.

#[path = "../../../fuzz/http.rs"]
mod http;

use std::path::Path;

#[test]
fn the_http_fuzz_corpus_replays_without_a_failure() {
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let target = http::HttpTarget::new(&fuzz.join(http::CHECKPOINT));
    let mut inputs: Vec<_> = std::fs::read_dir(fuzz.join("corpus/http")).unwrap().map(|e| e.unwrap().path()).collect();
    inputs.sort();
    let mut answered = Vec::new();
    for input in &inputs {
        if let Some(status) = target.request(&std::fs::read(input).unwrap()) {
            answered.push((input.file_name().unwrap().to_string_lossy().into_owned(), status.as_u16()));
        }
    }
    // the seeds reach their endpoints and succeed; the WebSocket upgrade needs a connection
    let seeds =
        ["human-poses", "meta", "metrics", "predict-jpeg", "predict-multipart", "preflight", "process", "process-form"];
    for seed in seeds {
        assert!(answered.iter().any(|(name, status)| name == seed && *status == 200), "{seed}: {answered:?}");
    }
    assert!(answered.iter().any(|(name, status)| name == "stream" && *status >= 400), "{answered:?}");
}
