//! `GET /`: a page (plain HTML and JavaScript, served by the binary, no build step) that
//! uploads an image to `POST /v1/predict` or streams the webcam through `GET /v1/stream`, and
//! draws the poses on a canvas in openpifpaf's colours (connection `i` in `tab20[i % 20]`),
//! with track ids and the frames per second. `GET /v1/meta` gives it the skeleton.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::{Html, IntoResponse, Response};

use crate::State as ServerState;

pub(crate) async fn index() -> Html<&'static str> {
    Html(include_str!("page/index.html"))
}

pub(crate) async fn script() -> Response {
    ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], include_str!("page/page.js")).into_response()
}

pub(crate) async fn meta(State(state): State<Arc<ServerState>>) -> Json<serde_json::Value> {
    Json(state.meta.clone())
}
