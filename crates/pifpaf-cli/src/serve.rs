//! `pifpaf serve`: the network behind HTTP and WebSocket endpoints (the library's
//! [`pifpaf_serve`]), `predict`'s flags the defaults of every request, until SIGTERM or Ctrl-C.

use std::net::SocketAddr;
use std::time::Duration;

use anyhow::{Context, Result};
use pifpaf_serve::{BatchConfig, Limits, ServeConfig, Service};

use crate::decoder_args::DecoderArgs;
use crate::network::NetworkArgs;
use crate::video::TrackerArgs;

/// Serve poses over HTTP and WebSocket: `POST /v1/predict` (an image -> openpifpaf's
/// predictions JSON), `GET /v1/stream` (WebSocket: frames -> tracked poses),
/// openpifpafwebdemo's `POST /process` and `POST /v1/human-poses`, a page at `/`,
/// `GET /healthz`, `GET /metrics` (Prometheus).
///
/// Prints `pifpaf serve: listening on http://ADDRESS` once it listens (`--port 0`: a free
/// port). SIGTERM or Ctrl-C stops it gracefully: requests in flight are answered, new ones
/// refused.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    network: NetworkArgs,
    /// The address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// The port to listen on (0: any free port).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Rescale every image's long edge to this many pixels unless a request asks for another
    /// (`?long_edge=`).
    #[arg(long)]
    long_edge: Option<u32>,
    /// Also read the dense-connection CAF head `caf25`.
    #[arg(long)]
    dense_connections: bool,
    /// The most images in one network batch (concurrent requests of one input size).
    #[arg(long, default_value_t = BatchConfig::default().max_batch)]
    max_batch: usize,
    /// How long the first image of a batch waits for others, in milliseconds.
    #[arg(long, default_value_t = BatchConfig::default().max_wait.as_millis() as u64)]
    max_wait_ms: u64,
    /// The most image requests in progress at once (read, decoded, waiting for or in the
    /// network); beyond, 503 and Retry-After before the body is read.
    #[arg(long, default_value_t = BatchConfig::default().queue_size)]
    queue_size: usize,
    /// The largest request body or stream frame, in bytes (413 beyond).
    #[arg(long, default_value_t = Limits::default().max_body_bytes)]
    max_body_bytes: usize,
    /// The most pixels of an image (413 beyond), checked in its header before decoding.
    #[arg(long, default_value_t = Limits::default().max_image_pixels)]
    max_image_pixels: u64,
    /// The longest image side, and the largest long edge a request may ask for.
    #[arg(long, default_value_t = Limits::default().max_image_side)]
    max_image_side: u32,
    /// A request's time limit in milliseconds (503 beyond).
    #[arg(long, default_value_t = Limits::default().request_timeout.as_millis() as u64)]
    request_timeout_ms: u64,
    /// The most WebSocket streams open at once (503 beyond).
    #[arg(long, default_value_t = Limits::default().max_streams)]
    max_streams: usize,
    #[command(flatten)]
    tracker: TrackerArgs,
    #[command(flatten)]
    decoder: DecoderArgs,
}

impl Args {
    fn config(&self) -> ServeConfig {
        ServeConfig {
            long_edge: self.long_edge,
            decoder: self.decoder.options(),
            dense_connections: self.dense_connections,
            tracker: self.tracker.config(self.decoder.config()),
            batching: BatchConfig {
                max_batch: self.max_batch,
                max_wait: Duration::from_millis(self.max_wait_ms),
                queue_size: self.queue_size,
            },
            limits: Limits {
                max_body_bytes: self.max_body_bytes,
                max_image_pixels: self.max_image_pixels,
                max_image_side: self.max_image_side,
                request_timeout: Duration::from_millis(self.request_timeout_ms),
                max_streams: self.max_streams,
            },
        }
    }
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let network = args.network.load(quiet)?;
    let service = Service::new(network, args.config()).map_err(|e| match e {
        pifpaf_serve::Error::Network(e) => crate::network::flagged(e),
        e => e.into(),
    })?;
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().context("cannot start tokio")?;
    runtime.block_on(async {
        let address = format!("{}:{}", args.host, args.port);
        let listener =
            tokio::net::TcpListener::bind(&address).await.with_context(|| format!("cannot listen on {address}"))?;
        let local: SocketAddr = listener.local_addr()?;
        eprintln!("pifpaf serve: listening on http://{local}");
        pifpaf_serve::serve(listener, service, terminated()).await.context("serving")?;
        eprintln!("pifpaf serve: stopped");
        Ok(())
    })
}

/// Completes on SIGTERM or Ctrl-C (SIGINT).
async fn terminated() {
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        () = term => {}
    }
}
