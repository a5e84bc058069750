//! The `http` fuzz target's body: an input is a raw HTTP/1.1 request (request line, headers,
//! body), parsed with `httparse` as hyper parses it and sent through `pifpaf serve`'s endpoints
//! (`pifpaf_serve::Service::router`, the detector fixture behind it): the query options, the
//! multipart and raw image bodies, openpifpafwebdemo's data URLs and JSON, the image limits.
//! What must hold: every request is answered, never with a 500 (a panic or an internal error),
//! and the answer's body reads. The limits are small so that images that decode run the network
//! quickly. `crates/pifpaf-serve/tests/fuzz_corpus.rs` replays the corpus through it.

use std::path::Path;
use std::time::Duration;

use axum::body::Body;
use axum::http::StatusCode;
use pifpaf_nn::{DeviceName, LoadOptions, Network};
use pifpaf_serve::{BatchConfig, Limits, ServeConfig, Service};
use tower::ServiceExt;

/// The detector fixture the fuzzer's server runs (relative to the `fuzz/` crate).
pub const CHECKPOINT: &str = "../../shared/reference/fixtures/detector/shufflenetv2k16-detector.pkl";

/// A server on one network, and the runtime its requests run on.
pub struct HttpTarget {
    runtime: tokio::runtime::Runtime,
    router: axum::Router,
}

impl HttpTarget {
    /// The server of the checkpoint `path`, with small limits.
    pub fn new(path: &Path) -> Self {
        let device = DeviceName::Cpu.device().expect("the CPU device");
        let network = Network::from_checkpoint(path, &device, LoadOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let limits = Limits {
            max_body_bytes: 1 << 20,
            max_image_pixels: 96 * 96,
            max_image_side: 128,
            request_timeout: Duration::from_secs(20),
            max_streams: 2,
        };
        let batching = BatchConfig { max_batch: 2, max_wait: Duration::ZERO, queue_size: 4 };
        let config = ServeConfig { batching, limits, ..ServeConfig::default() };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .expect("a tokio runtime");
        let router = Service::new(network, config).expect("the service").router();
        Self { runtime, router }
    }

    /// Sends `data` if it parses as an HTTP request, checks the answer and returns its status.
    pub fn request(&self, data: &[u8]) -> Option<StatusCode> {
        let request = parse(data)?;
        let router = self.router.clone();
        self.runtime.block_on(async move {
            let response = router.oneshot(request).await.expect("the router is infallible");
            let status = response.status();
            let body = axum::body::to_bytes(response.into_body(), usize::MAX).await;
            let body = body.expect("the answer's body reads");
            assert_ne!(status, StatusCode::INTERNAL_SERVER_ERROR, "{}", String::from_utf8_lossy(&body));
            Some(status)
        })
    }
}

/// The request of `data`: its head as `httparse` reads it, the rest its body; `None` where the
/// head is incomplete or invalid (hyper would answer 400 without calling the service).
fn parse(data: &[u8]) -> Option<axum::http::Request<Body>> {
    let mut headers = [httparse::EMPTY_HEADER; 32];
    let mut head = httparse::Request::new(&mut headers);
    let httparse::Status::Complete(length) = head.parse(data).ok()? else { return None };
    let mut request = axum::http::Request::builder().method(head.method?).uri(head.path?);
    for header in head.headers.iter() {
        request = request.header(header.name, header.value);
    }
    request.body(Body::from(data[length..].to_vec())).ok()
}
