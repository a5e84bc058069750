//! `GET /v1/stream`: a WebSocket of a camera or video, tracked online (paper Sec. IV-B).
//!
//! Each binary message is one frame (JPEG or PNG); each frame gets one text message back, the
//! line `pifpaf video --json-output` writes for it: `{"frame": n, "predictions": [...]}` with
//! each pose's `track_id`. A frame that cannot be read gets `{"frame": n, "error": "..."}` and
//! the stream goes on. The text message `reset` starts a new sequence. Every connection has a
//! tracker of its own (a tracking network's feature cache included); query options
//! `long_edge` and the decoder's apply to the connection. At most `max_streams` are open.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade, close_code};
use axum::response::Response;
use pifpaf::preprocess::Preprocess;
use pifpaf::video::FramePredictions;
use pifpaf_nn::tracker::{Tracker, TrackerConfig};

use crate::predict::Pairs;
use crate::{ApiError, State as ServerState, blocking, decode_checked};

pub(crate) async fn stream(
    State(state): State<Arc<ServerState>>,
    query: Pairs,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let options = state.options(query, &[])?;
    let slot = StreamSlot::take(&state)?;
    let preprocess = Preprocess::predictor(options.long_edge, 1).map_err(ApiError::from_core)?;
    let config = TrackerConfig { cif_caf: options.decoder.config(), ..state.config.tracker.clone() };
    let tracker = Tracker::new(state.network.clone(), preprocess, &config).map_err(ApiError::from_network)?;
    let limit = state.config.limits.max_body_bytes;
    Ok(upgrade.max_message_size(limit).max_frame_size(limit).on_upgrade(move |socket| run(slot, socket, tracker)))
}

/// A place among the open streams, given back when dropped.
struct StreamSlot(Arc<ServerState>);

impl StreamSlot {
    fn take(state: &Arc<ServerState>) -> Result<Self, ApiError> {
        let max = state.config.limits.max_streams;
        let open = state.streams.fetch_add(1, Ordering::SeqCst);
        if open >= max {
            state.streams.fetch_sub(1, Ordering::SeqCst);
            return Err(ApiError::TooManyStreams { open });
        }
        state.metrics.streams.inc();
        Ok(Self(Arc::clone(state)))
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.metrics.streams.dec();
        self.0.streams.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The frames of one connection, until it closes or the server shuts down.
async fn run(slot: StreamSlot, mut socket: WebSocket, mut tracker: Tracker) {
    let state = Arc::clone(&slot.0);
    let mut shutdown = state.shutdown.subscribe();
    let closing = async move {
        let _ = shutdown.wait_for(|&down| down).await;
    };
    tokio::pin!(closing);
    let mut index = 0u64;
    loop {
        let message = tokio::select! {
            message = socket.recv() => message,
            () = &mut closing => {
                let frame = CloseFrame { code: close_code::AWAY, reason: "the server is shutting down".into() };
                let _ = socket.send(Message::Close(Some(frame))).await;
                return;
            }
        };
        let reply = match message {
            None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            Some(Ok(Message::Text(text))) if text.trim() == "reset" => {
                tracker.reset();
                index = 0;
                continue;
            }
            Some(Ok(Message::Text(_))) => serde_json::json!({
                "error": "send frames as binary messages (JPEG or PNG); the text message `reset` starts a new sequence"
            }),
            Some(Ok(Message::Binary(bytes))) => {
                let limits = state.config.limits;
                let tracked = blocking(move || {
                    let poses = decode_checked(&bytes, &limits)
                        .and_then(|image| tracker.track(&image).map_err(ApiError::from_network));
                    Ok((tracker, poses))
                })
                .await;
                let Ok((returned, poses)) = tracked else {
                    let frame = CloseFrame { code: close_code::ERROR, reason: "the tracker failed".into() };
                    let _ = socket.send(Message::Close(Some(frame))).await;
                    return;
                };
                tracker = returned;
                let reply = match poses {
                    Ok(poses) => {
                        state.metrics.frame();
                        serde_json::to_value(FramePredictions::new(index, &poses)).unwrap_or_default()
                    }
                    Err(error) => serde_json::json!({"frame": index + 1, "error": error.to_string()}),
                };
                index += 1;
                reply
            }
        };
        if socket.send(Message::Text(reply.to_string().into())).await.is_err() {
            return;
        }
    }
}
