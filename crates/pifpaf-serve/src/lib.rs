//! pifpaf as a service: poses of images over HTTP, tracked poses of a camera stream over a
//! WebSocket, a browser page, openpifpafwebdemo's endpoints, health and Prometheus metrics —
//! what `pifpaf serve` runs, on axum and tokio.
//!
//! Requests go through one network ([`Service::new`]): their images are decoded and
//! preprocessed on worker threads, wait in a bounded queue, run on the network in dynamic
//! batches ([`BatchConfig`]: images of one input size, up to `max_batch`, the first waiting at
//! most `max_wait`) and are decoded on worker threads again. Every request is bounded
//! ([`Limits`]): its body, its image's pixels, its time; a full queue answers 503 with
//! `Retry-After`; a bad request is a 4xx with a JSON error naming the problem; a panic is a 500
//! and the server goes on. [`serve`] stops gracefully: the listener closes, requests in flight
//! finish, streams are closed with a close frame.
//!
//! | endpoint | what |
//! | --- | --- |
//! | `POST /v1/predict` | an image body (JPEG, PNG; or multipart) -> openpifpaf's predictions JSON, in image pixels; query options `long_edge` and the decoder's (`seed_threshold`, ...) |
//! | `GET /v1/stream` | WebSocket: binary frames in, one JSON line per frame out (`pifpaf video --json-output`'s, track ids included), a tracker per connection |
//! | `POST /process` | openpifpafwebdemo's original endpoint: `{"image": "data:image/...;base64,..."}` -> its keypoint sets |
//! | `POST /v1/human-poses` | openpifpafwebdemo's current endpoint: an image body -> its normalized annotations |
//! | `GET /v1/meta` | the keypoints, skeleton and colours the page draws with |
//! | `GET /` | the page: an uploaded image or the webcam, poses drawn |
//! | `GET /healthz`, `GET /metrics` | health; Prometheus text format |
//!
//! ```no_run
//! use pifpaf_nn::{DeviceName, LoadOptions, Network};
//! use pifpaf_serve::{ServeConfig, Service};
//!
//! # async fn run() -> Result<(), Box<dyn std::error::Error>> {
//! let device = DeviceName::Cpu.device()?;
//! let network = Network::from_checkpoint("shufflenetv2k16.pkl".as_ref(), &device, LoadOptions::default())?;
//! let service = Service::new(network, ServeConfig::default())?;
//! let listener = tokio::net::TcpListener::bind("127.0.0.1:8080").await?;
//! pifpaf_serve::serve(listener, service, async { tokio::signal::ctrl_c().await.ok(); }).await?;
//! # Ok(())
//! # }
//! ```

use std::future::Future;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State as Extract};
use axum::http::{Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use pifpaf::annotation::Annotation;
use pifpaf::decoder::DecoderOptions;
use pifpaf::headmeta::HeadMeta;
use pifpaf::image::RgbImage;
use pifpaf::preprocess::{Preprocess, decode_image, image_size};
use pifpaf_nn::tracker::TrackerConfig;
use pifpaf_nn::{Network, PoseDecoder};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::cors::{Any, CorsLayer};

mod batcher;
mod error;
mod metrics;
mod options;
mod page;
mod predict;
mod stream;
mod webdemo;

pub use batcher::BatchConfig;
pub use error::{ApiError, Error};

use batcher::Batcher;
use metrics::Metrics;
use options::RequestOptions;

/// What a request may ask of the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// The largest request body or stream message (`--max-body-bytes`); beyond, 413.
    pub max_body_bytes: usize,
    /// The most pixels of an image (`--max-image-pixels`), read from its header before it is
    /// decoded; beyond, 413.
    pub max_image_pixels: u64,
    /// The longest image side and the largest `long_edge` (`--max-image-side`).
    pub max_image_side: u32,
    /// A request's time from its body read to its answer (`--request-timeout-ms`); beyond, 503.
    pub request_timeout: Duration,
    /// The most WebSocket streams open at once (`--max-streams`); beyond, 503.
    pub max_streams: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 32 << 20,
            max_image_pixels: 4096 * 4096,
            max_image_side: 8192,
            request_timeout: Duration::from_secs(30),
            max_streams: 8,
        }
    }
}

/// How the server predicts, batches and bounds its work.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServeConfig {
    /// Every request's long edge unless it asks for another (`--long-edge`; `None`: images as
    /// they are).
    pub long_edge: Option<u32>,
    /// Every request's decoder options unless it overrides some (the decoder flags).
    pub decoder: DecoderOptions,
    /// Also read the dense-connection CAF head `caf25`.
    pub dense_connections: bool,
    /// How streams track; its CIF/CAF decoder is the stream's decoder options.
    pub tracker: TrackerConfig,
    /// Dynamic batching.
    pub batching: BatchConfig,
    /// Limits.
    pub limits: Limits,
}

/// A network behind the server's endpoints.
#[derive(Clone)]
pub struct Service {
    state: Arc<State>,
}

/// What every request reads.
struct State {
    network: Network,
    config: ServeConfig,
    defaults: RequestOptions,
    decoder: Arc<PoseDecoder>,
    batcher: Batcher,
    metrics: Arc<Metrics>,
    meta: serde_json::Value,
    /// One permit per image request in progress (`queue_size`).
    admission: Arc<Semaphore>,
    shutdown: watch::Sender<bool>,
    streams: AtomicUsize,
}

impl Service {
    /// The service of `network`: its decoder built and its batching thread started.
    pub fn new(network: Network, config: ServeConfig) -> Result<Self, Error> {
        let batching = config.batching;
        if batching.max_batch == 0 || batching.queue_size == 0 {
            return Err(Error::Config {
                what: "batching",
                reason: "--max-batch and --queue-size must be at least 1".into(),
            });
        }
        if config.limits.max_streams == 0 || config.limits.max_body_bytes == 0 {
            return Err(Error::Config {
                what: "limits",
                reason: "--max-streams and --max-body-bytes must be at least 1".into(),
            });
        }
        let defaults = RequestOptions { long_edge: config.long_edge, decoder: config.decoder.clone() };
        check_long_edge(defaults.long_edge, &config.limits)
            .map_err(|e| Error::Config { what: "--long-edge", reason: e.to_string() })?;
        let decoder = Arc::new(network.decoder(config.decoder.config(), config.dense_connections)?);
        let meta = meta(&network)?;
        let metrics = Arc::new(Metrics::new(batching.max_batch));
        let batcher = Batcher::start(network.clone(), batching, Arc::clone(&metrics))
            .map_err(|e| Error::Config { what: "the network's thread", reason: e.to_string() })?;
        let (shutdown, _) = watch::channel(false);
        let admission = Arc::new(Semaphore::new(batching.queue_size));
        let streams = AtomicUsize::new(0);
        let state = State { network, config, defaults, decoder, batcher, metrics, meta, admission, shutdown, streams };
        Ok(Self { state: Arc::new(state) })
    }

    /// The endpoints (see the crate docs), for a server of one's own.
    pub fn router(&self) -> Router {
        let state = Arc::clone(&self.state);
        let cors = CorsLayer::new()
            .allow_origin(Any)
            .allow_methods([Method::GET, Method::POST])
            .allow_headers([header::CONTENT_TYPE]);
        Router::new()
            .route("/", get(page::index))
            .route("/page.js", get(page::script))
            .route("/v1/meta", get(page::meta))
            .route("/v1/predict", post(predict::predict))
            .route("/v1/stream", get(stream::stream))
            .route("/process", post(webdemo::process))
            .route("/v1/human-poses", post(webdemo::human_poses))
            .route("/healthz", get(healthz))
            .route("/metrics", get(metrics))
            .layer(CatchPanicLayer::custom(|panic: Box<dyn std::any::Any + Send>| {
                let reason = batcher::panic_message(&*panic);
                tracing::error!("a request panicked: {reason}");
                ApiError::Internal(format!("the request failed: {reason}")).into_response()
            }))
            .layer(middleware::from_fn_with_state(Arc::clone(&state), record))
            .layer(DefaultBodyLimit::max(self.state.config.limits.max_body_bytes))
            .layer(cors)
            .with_state(state)
    }
}

/// Serves `service` on `listener` until `shutdown` completes, then stops gracefully: no new
/// connections, the requests in flight answered, the streams closed (each given up to 10 s).
pub async fn serve(
    listener: tokio::net::TcpListener,
    service: Service,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let state = Arc::clone(&service.state);
    let signal = {
        let state = Arc::clone(&state);
        async move {
            shutdown.await;
            tracing::info!("shutting down: answering the requests in flight");
            state.shutdown.send_replace(true);
        }
    };
    axum::serve(listener, service.router()).with_graceful_shutdown(signal).await?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while state.streams.load(Ordering::SeqCst) > 0 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}

/// Records every answer in the metrics.
async fn record(Extract(state): Extract<Arc<State>>, request: Request, next: Next) -> Response {
    let path = request.extensions().get::<MatchedPath>().map_or("other", |p| p.as_str()).to_owned();
    let started = Instant::now();
    let response = next.run(request).await;
    state.metrics.request(&path, response.status().as_u16(), started.elapsed());
    response
}

/// `GET /healthz`: 200 while serving, 503 once shutting down.
async fn healthz(Extract(state): Extract<Arc<State>>) -> Response {
    match *state.shutdown.borrow() {
        false => axum::Json(serde_json::json!({"status": "ok"})).into_response(),
        true => (StatusCode::SERVICE_UNAVAILABLE, axum::Json(serde_json::json!({"status": "shutting down"})))
            .into_response(),
    }
}

/// `GET /metrics`.
async fn metrics(Extract(state): Extract<Arc<State>>) -> Response {
    state.metrics.queue_depth.set(state.batcher.waiting() as i64);
    let content_type = "application/openmetrics-text; version=1.0.0; charset=utf-8";
    ([(header::CONTENT_TYPE, content_type)], state.metrics.encode()).into_response()
}

/// The page's description of the network's poses: keypoint names, the skeleton (0-based) and
/// openpifpaf's connection colours (`tab20`).
fn meta(network: &Network) -> Result<serde_json::Value, Error> {
    let keypoints = network.heads.iter().find_map(|head| match head {
        HeadMeta::Cif(cif) => Some(cif.keypoints.clone()),
        _ => None,
    });
    let skeleton: Vec<[usize; 2]> = network.draw_skeleton()?.iter().map(|&(a, b)| [a, b]).collect();
    let colors: Vec<String> = pifpaf::draw::TAB20.iter().map(|[r, g, b]| format!("#{r:02x}{g:02x}{b:02x}")).collect();
    Ok(serde_json::json!({ "keypoints": keypoints, "skeleton": skeleton, "colors": colors }))
}

/// An admitted request's place among those in progress ([`State::admit`]).
type Admission = Arc<OwnedSemaphorePermit>;

/// The name request bodies have in errors.
const BODY: &str = "request body";

/// `long_edge` within the limits.
fn check_long_edge(long_edge: Option<u32>, limits: &Limits) -> Result<(), ApiError> {
    match long_edge {
        Some(edge) if edge > limits.max_image_side => {
            Err(ApiError::TooLarge(format!("long edge {edge}: beyond the server's {} pixels", limits.max_image_side)))
        }
        _ => Ok(()),
    }
}

/// Decodes an image body, after checking its size in its header against the limits.
fn decode_checked(bytes: &[u8], limits: &Limits) -> Result<RgbImage, ApiError> {
    let name = Path::new(BODY);
    if bytes.is_empty() {
        return Err(ApiError::BadRequest(format!("{BODY}: empty; send an image's bytes (JPEG or PNG)")));
    }
    let (w, h) = image_size(bytes, name).map_err(ApiError::from_core)?;
    if w.max(h) > limits.max_image_side || u64::from(w) * u64::from(h) > limits.max_image_pixels {
        return Err(ApiError::TooLarge(format!(
            "{BODY}: an image of {w}x{h} pixels, beyond the server's {} pixels a side and {} pixels",
            limits.max_image_side, limits.max_image_pixels
        )));
    }
    decode_image(bytes, name).map_err(ApiError::from_core)
}

/// One image's poses, in its own pixels.
struct Predicted {
    poses: Vec<Annotation>,
    width: u32,
    height: u32,
    /// Decoding and preprocessing the image.
    preprocessing: Duration,
}

impl State {
    /// Admits one image request, before its body is read: a place among the `queue_size`
    /// requests in progress, given back once every piece of its work holding a clone is done
    /// (a request that timed out keeps it until its worker finishes); [`ApiError::QueueFull`]
    /// when there is none.
    fn admit(&self) -> Result<Admission, ApiError> {
        let in_progress = self.config.batching.queue_size;
        let permit = Arc::clone(&self.admission).try_acquire_owned();
        Ok(Arc::new(permit.map_err(|_| ApiError::QueueFull { in_progress })?))
    }

    /// A request's options from its query (the names in `ignored` skipped), checked before its
    /// body is read.
    fn options(&self, query: predict::Pairs, ignored: &[&str]) -> Result<RequestOptions, ApiError> {
        let options = RequestOptions::parse(&predict::pairs(query)?, &self.defaults, ignored)?;
        check_long_edge(options.long_edge, &self.config.limits)?;
        Ok(options)
    }

    /// The decoder of `options`: the server's own unless they differ from its settings.
    fn decoder_for(&self, options: &DecoderOptions) -> Result<Arc<PoseDecoder>, ApiError> {
        if *options == self.config.decoder {
            return Ok(Arc::clone(&self.decoder));
        }
        let decoder = self.network.decoder(options.config(), self.config.dense_connections);
        Ok(Arc::new(decoder.map_err(ApiError::from_network)?))
    }

    /// The poses of an encoded image of an admitted request, within the request timeout.
    async fn predict(
        self: &Arc<Self>,
        bytes: axum::body::Bytes,
        options: RequestOptions,
        admission: Admission,
    ) -> Result<Predicted, ApiError> {
        let timeout = self.config.limits.request_timeout;
        let work = self.predict_now(bytes, options, admission);
        tokio::time::timeout(timeout, work).await.map_err(|_| ApiError::Timeout(timeout))?
    }

    async fn predict_now(
        self: &Arc<Self>,
        bytes: axum::body::Bytes,
        options: RequestOptions,
        admission: Admission,
    ) -> Result<Predicted, ApiError> {
        let decoder = self.decoder_for(&options.decoder)?;
        let preprocess = Preprocess::predictor(options.long_edge, 1).map_err(ApiError::from_core)?;
        let limits = self.config.limits;
        let started = Instant::now();
        let held = Arc::clone(&admission);
        let (width, height, prepared) = blocking(move || {
            let _held = held;
            let image = decode_checked(&bytes, &limits)?;
            let prepared = preprocess.apply(&image).map_err(ApiError::from_core)?;
            Ok((image.width(), image.height(), prepared))
        })
        .await?;
        let preprocessing = started.elapsed();
        let transform = prepared.transform;
        let answer = self.batcher.submit(prepared, Arc::clone(&admission))?;
        let fields = answer.await.map_err(|_| ApiError::Internal("the network's thread has stopped".into()))??;
        let poses = blocking(move || {
            let _held = admission;
            let poses = decoder.decode(&fields).map_err(ApiError::from_network)?;
            Ok(poses.iter().map(|pose| transform.apply(pose)).collect())
        })
        .await?;
        self.metrics.image();
        Ok(Predicted { poses, width, height, preprocessing })
    }
}

/// Runs `work` on tokio's blocking threads; its panic is an [`ApiError::Internal`].
async fn blocking<T: Send + 'static>(
    work: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    match tokio::task::spawn_blocking(work).await {
        Ok(result) => result,
        Err(error) => Err(ApiError::Internal(match error.try_into_panic() {
            Ok(panic) => format!("a worker failed: {}", batcher::panic_message(&*panic)),
            Err(error) => format!("a worker failed: {error}"),
        })),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panicking_worker_is_an_internal_error() {
        let runtime = tokio::runtime::Builder::new_current_thread().build().unwrap();
        let outcome = runtime.block_on(blocking::<()>(|| panic!("a broken field")));
        assert_eq!(outcome, Err(ApiError::Internal("a worker failed: a broken field".into())));
        assert_eq!(runtime.block_on(blocking(|| Ok(3))), Ok(3));
    }

    #[test]
    fn images_beyond_the_limits_are_refused_from_their_header() {
        let limits = Limits { max_image_pixels: 100, max_image_side: 20, ..Limits::default() };
        let mut png = Vec::new();
        let image = RgbImage::from_pixel(12, 9, pifpaf::image::Rgb([1, 2, 3]));
        image.write_to(&mut std::io::Cursor::new(&mut png), pifpaf::image::ImageFormat::Png).unwrap();
        assert!(matches!(decode_checked(&png, &limits), Err(ApiError::TooLarge(m)) if m.contains("12x9")));
        assert_eq!(decode_checked(&png, &Limits::default()).unwrap(), image);
        assert!(matches!(decode_checked(b"", &limits), Err(ApiError::BadRequest(_))));
        assert!(check_long_edge(Some(21), &limits).is_err() && check_long_edge(Some(20), &limits).is_ok());
    }
}
