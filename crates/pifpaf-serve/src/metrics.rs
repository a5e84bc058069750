//! `GET /metrics`: the server's counters in Prometheus' text format (prometheus-client):
//! requests by path and status, their latency, network batch sizes, the queue's depth, open
//! streams, images and frames done and the frames per second of the last ten seconds.

use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::AtomicU64;
use std::time::{Duration, Instant};

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets, linear_buckets};
use prometheus_client::registry::Registry;

/// The window of the frames-per-second gauge.
const FPS_WINDOW: Duration = Duration::from_secs(10);
/// The most frame times kept for it (10 s at 10,000 frames per second).
const FPS_SAMPLES: usize = 100_000;

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    path: String,
    status: u16,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct PathLabels {
    path: String,
}

type Latency = Family<PathLabels, Histogram, fn() -> Histogram>;

/// The server's metrics.
pub(crate) struct Metrics {
    registry: Registry,
    requests: Family<RequestLabels, Counter>,
    latency: Latency,
    /// Images per network batch.
    pub batch_size: Histogram,
    /// Images waiting for the network.
    pub queue_depth: Gauge,
    /// Open WebSocket streams.
    pub streams: Gauge,
    images: Counter,
    frames: Counter,
    fps: Gauge<f64, AtomicU64>,
    recent: Mutex<VecDeque<Instant>>,
}

impl Metrics {
    /// The metrics, registered; `max_batch` sets the batch-size buckets.
    pub fn new(max_batch: usize) -> Self {
        let mut registry = Registry::with_prefix("pifpaf");
        let requests = Family::<RequestLabels, Counter>::default();
        registry.register("http_requests", "HTTP requests answered, by path and status", requests.clone());
        let latency: Latency = Family::new_with_constructor(|| Histogram::new(exponential_buckets(0.005, 2.0, 14)));
        registry.register("http_request_duration_seconds", "Time to answer a request, by path", latency.clone());
        let batch_size = Histogram::new(linear_buckets(1.0, 1.0, max_batch.clamp(1, 1024) as u16));
        registry.register("batch_size", "Images per network batch", batch_size.clone());
        let queue_depth = Gauge::default();
        registry.register("queue_depth", "Images waiting for the network", queue_depth.clone());
        let streams = Gauge::default();
        registry.register("streams", "Open WebSocket streams (GET /v1/stream)", streams.clone());
        let images = Counter::default();
        registry.register("images", "Images predicted", images.clone());
        let frames = Counter::default();
        registry.register("frames", "Stream frames tracked", frames.clone());
        let fps = Gauge::<f64, AtomicU64>::default();
        registry.register("frames_per_second", "Images and frames done per second, over the last 10 s", fps.clone());
        Self {
            registry,
            requests,
            latency,
            batch_size,
            queue_depth,
            streams,
            images,
            frames,
            fps,
            recent: Mutex::new(VecDeque::new()),
        }
    }

    /// One request answered.
    pub fn request(&self, path: &str, status: u16, took: Duration) {
        self.requests.get_or_create(&RequestLabels { path: path.to_owned(), status }).inc();
        self.latency.get_or_create(&PathLabels { path: path.to_owned() }).observe(took.as_secs_f64());
    }

    /// One image predicted.
    pub fn image(&self) {
        self.images.inc();
        self.done();
    }

    /// One stream frame tracked.
    pub fn frame(&self) {
        self.frames.inc();
        self.done();
    }

    fn done(&self) {
        let mut recent = self.recent.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let now = Instant::now();
        recent.push_back(now);
        while recent.len() > FPS_SAMPLES || recent.front().is_some_and(|&t| now - t > FPS_WINDOW) {
            recent.pop_front();
        }
    }

    /// The text exposition format.
    pub fn encode(&self) -> String {
        {
            let mut recent = self.recent.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            let now = Instant::now();
            while recent.front().is_some_and(|&t| now - t > FPS_WINDOW) {
                recent.pop_front();
            }
            self.fps.set(recent.len() as f64 / FPS_WINDOW.as_secs_f64());
        }
        let mut text = String::new();
        // writing to a String cannot fail
        let _ = prometheus_client::encoding::text::encode(&mut text, &self.registry);
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_text_format_has_every_metric() {
        let metrics = Metrics::new(4);
        metrics.request("/v1/predict", 200, Duration::from_millis(30));
        metrics.request("/v1/predict", 413, Duration::from_millis(1));
        metrics.batch_size.observe(3.0);
        metrics.image();
        metrics.frame();
        let text = metrics.encode();
        for line in [
            "pifpaf_http_requests_total{path=\"/v1/predict\",status=\"200\"} 1",
            "pifpaf_http_requests_total{path=\"/v1/predict\",status=\"413\"} 1",
            "pifpaf_http_request_duration_seconds_count{path=\"/v1/predict\"} 2",
            "pifpaf_batch_size_bucket{le=\"3.0\"} 1",
            "pifpaf_images_total 1",
            "pifpaf_frames_total 1",
            "pifpaf_frames_per_second 0.2",
            "pifpaf_queue_depth 0",
        ] {
            assert!(text.lines().any(|l| l == line), "{line} not in\n{text}");
        }
    }
}
