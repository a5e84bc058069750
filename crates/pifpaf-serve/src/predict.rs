//! `POST /v1/predict`: an image in the body (its bytes, or a multipart form with the image as
//! a file or as the field `image`) -> openpifpaf's predictions JSON (`.predictions.json`, the
//! list `pifpaf predict` writes), in the image's pixels. Query options: `long_edge` and the
//! decoder's options (`?seed_threshold=0.3&force_complete_pose=true`).

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::QueryRejection;
use axum::extract::{FromRequest, Multipart, Query, Request, State};
use axum::http::{StatusCode, header};
use pifpaf::annotation::AnnotationJson;

use crate::{ApiError, State as ServerState};

/// A query's `(name, value)` pairs.
pub(crate) type Pairs = Result<Query<Vec<(String, String)>>, QueryRejection>;

/// The query's pairs, a malformed query a 400.
pub(crate) fn pairs(query: Pairs) -> Result<Vec<(String, String)>, ApiError> {
    query.map(|Query(pairs)| pairs).map_err(|e| ApiError::BadRequest(format!("query: {}", e.body_text())))
}

pub(crate) async fn predict(
    State(state): State<Arc<ServerState>>,
    query: Pairs,
    request: Request,
) -> Result<Json<Vec<AnnotationJson>>, ApiError> {
    let options = state.options(query, &[])?;
    let admission = state.admit()?;
    let bytes = image_body(request).await?;
    let predicted = state.predict(bytes, options, admission).await?;
    Ok(Json(predicted.poses.iter().map(|pose| pose.to_json()).collect()))
}

/// The image of a request: the body, or the image part of a multipart form. A body beyond the
/// limit is a 413.
pub(crate) async fn image_body(request: Request) -> Result<Bytes, ApiError> {
    let content_type = request.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("");
    let rejected = |status: StatusCode, text: String| match status {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::TooLarge(format!("request body: {text}")),
        _ => ApiError::BadRequest(format!("request body: {text}")),
    };
    if !content_type.starts_with("multipart/form-data") {
        return Bytes::from_request(request, &()).await.map_err(|e| rejected(e.status(), e.body_text()));
    }
    let mut form = Multipart::from_request(request, &()).await.map_err(|e| rejected(e.status(), e.body_text()))?;
    while let Some(field) = form.next_field().await.map_err(|e| rejected(e.status(), e.body_text()))? {
        if field.file_name().is_some() || matches!(field.name(), Some("image" | "file")) {
            return field.bytes().await.map_err(|e| rejected(e.status(), e.body_text()));
        }
    }
    Err(ApiError::BadRequest("request body: a multipart form without an image (a file, or the field `image`)".into()))
}
