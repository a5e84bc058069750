//! The `http` target: raw HTTP requests through `pifpaf serve`'s endpoints (`fuzz/http.rs`).
#![no_main]

#[path = "../http.rs"]
mod http;

use std::sync::LazyLock;

static TARGET: LazyLock<http::HttpTarget> = LazyLock::new(|| {
    let checkpoint = std::env::var_os("PIFPAF_FUZZ_CHECKPOINT")
        .map_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(http::CHECKPOINT), Into::into);
    http::HttpTarget::new(&checkpoint)
});

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = TARGET.request(data);
});
