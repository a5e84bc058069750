//! openpifpafwebdemo's endpoints, so that its front end runs against pifpaf unchanged.
//!
//! - `POST /process` (openpifpafwebdemo before its version 0.12, and its README): a JSON body
//!   `{"image": "data:image/png;base64,..."}` (or a form field `image`) -> a list of
//!   `{"coordinates": [[x, y, c], ...], "detection_id", "score", "width_height"}`, `x` divided
//!   by the image's width minus one and `y` by its height minus one, as its processor did.
//! - `POST /v1/human-poses` (its current front end): the image's bytes -> `{"annotations":
//!   [...], "width_height", "preprocessing_ms", "channel"}`, each annotation openpifpaf's
//!   `json_data(coordinate_digits=5)` after `rescale((1 / w, 1 / h))` with its keypoints as
//!   `[x, y, c]` triples. Its `pw` and `channel` parameters are accepted; `channel` is echoed
//!   (or made up), there is no feed.
//!
//! Both answer with `Access-Control-Allow-Origin: *` (the router's CORS layer).

use std::hash::{BuildHasher, RandomState};
use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::{Query, Request, State};
use base64::Engine;
use serde::Serialize;

use crate::predict::{Pairs, image_body};
use crate::{ApiError, State as ServerState};

/// The query parameters of openpifpafwebdemo that pifpaf has no use for.
const WEBDEMO_PARAMETERS: &[&str] = &["pw", "channel"];

/// One pose of `POST /process`.
#[derive(Debug, Serialize)]
pub(crate) struct KeypointSet {
    coordinates: Vec<[f32; 3]>,
    detection_id: usize,
    score: f32,
    width_height: [u32; 2],
}

pub(crate) async fn process(
    State(state): State<Arc<ServerState>>,
    query: Pairs,
    request: Request,
) -> Result<Json<Vec<KeypointSet>>, ApiError> {
    let options = state.options(query, WEBDEMO_PARAMETERS)?;
    let admission = state.admit()?;
    let image = data_url_image(&image_body(request).await?)?;
    let predicted = state.predict(image, options, admission).await?;
    let (sx, sy) = (1.0 / (predicted.width as f32 - 1.0).max(1.0), 1.0 / (predicted.height as f32 - 1.0).max(1.0));
    let sets = predicted
        .poses
        .iter()
        .enumerate()
        .map(|(detection_id, pose)| KeypointSet {
            coordinates: pose.keypoints.iter().map(|k| [k.x * sx, k.y * sy, k.confidence]).collect(),
            detection_id,
            score: pose.score,
            width_height: [predicted.width, predicted.height],
        })
        .collect();
    Ok(Json(sets))
}

/// The image bytes of `POST /process`'s body: the data URL in the JSON field or the form field
/// `image`.
fn data_url_image(body: &[u8]) -> Result<Bytes, ApiError> {
    let bad = |reason: &str| ApiError::BadRequest(format!("request body: {reason}"));
    let url = match body.iter().find(|b| !b.is_ascii_whitespace()) {
        Some(b'{') => {
            let json: serde_json::Value = serde_json::from_slice(body).map_err(|e| bad(&format!("not JSON: {e}")))?;
            json.get("image").and_then(|v| v.as_str()).map(str::to_owned)
        }
        _ => url_form_image(body),
    }
    .ok_or_else(|| bad("no image: send {\"image\": \"data:image/jpeg;base64,...\"}"))?;
    let (_, encoded) = url.split_once("base64,").ok_or_else(|| bad("the image is not a base64 data URL"))?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(encoded.trim())
        .map_err(|e| bad(&format!("the image's base64: {e}")))?;
    Ok(Bytes::from(bytes))
}

/// The field `image` of an `application/x-www-form-urlencoded` body.
fn url_form_image(body: &[u8]) -> Option<String> {
    let fields: Vec<(String, String)> = serde_urlencoded::from_bytes(body).ok()?;
    fields.into_iter().find(|(name, _)| name == "image").map(|(_, value)| value)
}

/// One pose of `POST /v1/human-poses`.
#[derive(Debug, Serialize)]
pub(crate) struct HumanPose {
    keypoints: Vec<[f64; 3]>,
    bbox: [f64; 4],
    score: f64,
    category_id: u32,
}

/// The answer of `POST /v1/human-poses`.
#[derive(Debug, Serialize)]
pub(crate) struct HumanPoses {
    annotations: Vec<HumanPose>,
    width_height: [u32; 2],
    preprocessing_ms: f64,
    channel: String,
}

pub(crate) async fn human_poses(
    State(state): State<Arc<ServerState>>,
    query: Pairs,
    request: Request,
) -> Result<Json<HumanPoses>, ApiError> {
    let channel = match &query {
        Ok(Query(pairs)) => pairs.iter().find(|(name, _)| name == "channel").map(|(_, value)| value.clone()),
        Err(_) => None,
    };
    let options = state.options(query, WEBDEMO_PARAMETERS)?;
    let admission = state.admit()?;
    let channel = channel
        .filter(|value| value.len() == 6 && value.chars().all(|c| c.is_ascii_alphanumeric()))
        .unwrap_or_else(new_channel);
    let predicted = state.predict(image_body(request).await?, options, admission).await?;
    let scale = [1.0 / f64::from(predicted.width), 1.0 / f64::from(predicted.height)];
    let annotations = predicted
        .poses
        .iter()
        .map(|pose| {
            let json = pose.rescaled(scale).json_data(5);
            HumanPose {
                keypoints: json.keypoints.chunks_exact(3).map(|k| [k[0], k[1], k[2]]).collect(),
                bbox: json.bbox,
                score: json.score,
                category_id: json.category_id,
            }
        })
        .collect();
    Ok(Json(HumanPoses {
        annotations,
        width_height: [predicted.width, predicted.height],
        preprocessing_ms: predicted.preprocessing.as_secs_f64() * 1e3,
        channel,
    }))
}

/// A channel name of six characters, as openpifpafwebdemo makes up.
fn new_channel() -> String {
    let mut bits = RandomState::new().hash_one(std::time::SystemTime::now());
    (0..6)
        .map(|_| {
            let c = b"abcdefghijklmnopqrstuvwxyz0123456789"[(bits % 36) as usize];
            bits /= 36;
            char::from(c)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_comes_from_a_data_url_in_json_or_a_form() {
        let json = br#"{"image": "data:image/png;base64,aGVsbG8=", "image_id": 3}"#;
        assert_eq!(data_url_image(json).unwrap(), Bytes::from_static(b"hello"));
        let form = b"image=data%3Aimage%2Fpng%3Bbase64%2CaGVsbG8%3D";
        assert_eq!(data_url_image(form).unwrap(), Bytes::from_static(b"hello"));
        for bad in
            [&b"{\"image\": 3}"[..], b"{not json", b"{\"image\": \"aGVsbG8=\"}", b"{\"image\": \"data:,base64,!!\"}"]
        {
            assert!(matches!(data_url_image(bad), Err(ApiError::BadRequest(_))), "{bad:?}");
        }
    }

    #[test]
    fn channels_are_six_characters() {
        assert_eq!(new_channel().len(), 6);
    }
}
