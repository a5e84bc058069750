//! What goes wrong: [`Error`] building a [`crate::Service`], [`ApiError`] answering a request
//! (a status and a JSON body `{"error": "..."}` naming the problem).

use std::time::Duration;

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// Building a service failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The network, its decoder or its tracker could not be set up.
    #[error(transparent)]
    Network(#[from] pifpaf_nn::Error),
    /// A setting is out of range.
    #[error("{what}: {reason}")]
    Config {
        /// The setting.
        what: &'static str,
        /// What is wrong with it.
        reason: String,
    },
}

/// A request that gets no poses, and why: each variant is one HTTP status.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApiError {
    /// 400: a body that is not an image, a truncated image, an unknown or malformed option.
    #[error("{0}")]
    BadRequest(String),
    /// 413: a body beyond `--max-body-bytes`, an image beyond the pixel limits.
    #[error("{0}")]
    TooLarge(String),
    /// 503 with `Retry-After`: as many image requests are in progress as the queue holds.
    #[error("{in_progress} requests are in progress, as many as the queue holds; retry later")]
    QueueFull {
        /// The requests in progress.
        in_progress: usize,
    },
    /// 503 with `Retry-After`: as many streams are open as the server takes.
    #[error("{open} streams are open, as many as the server takes; retry later")]
    TooManyStreams {
        /// The streams open.
        open: usize,
    },
    /// 503 with `Retry-After`: no result within the request timeout.
    #[error("no result within {0:?}; retry later")]
    Timeout(Duration),
    /// 500: the network or a worker failed (a panic included); the server goes on.
    #[error("{0}")]
    Internal(String),
}

impl ApiError {
    /// The HTTP status.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::BadRequest(_) => StatusCode::BAD_REQUEST,
            Self::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            Self::QueueFull { .. } | Self::TooManyStreams { .. } | Self::Timeout(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The error of the core library: the input's (400) or the server's (500).
    pub(crate) fn from_core(error: pifpaf::Error) -> Self {
        match error {
            pifpaf::Error::Image { .. } | pifpaf::Error::Invalid { .. } => Self::BadRequest(error.to_string()),
            error => Self::Internal(error.to_string()),
        }
    }

    /// The error of the network crate: a bad option or input (400) or the server's (500).
    pub(crate) fn from_network(error: pifpaf_nn::Error) -> Self {
        match error {
            pifpaf_nn::Error::Core(error) => Self::from_core(error),
            pifpaf_nn::Error::Input { .. } => Self::BadRequest(error.to_string()),
            error => Self::Internal(error.to_string()),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let mut response = (status, Json(serde_json::json!({ "error": self.to_string() }))).into_response();
        if status == StatusCode::SERVICE_UNAVAILABLE {
            response.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_json_with_their_status() {
        let response = ApiError::QueueFull { in_progress: 3 }.into_response();
        assert_eq!(response.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(response.headers()[header::RETRY_AFTER], "1");
        assert_eq!(response.headers()[header::CONTENT_TYPE], "application/json");
        let image = pifpaf::Error::Image { path: "request body".into(), reason: "truncated".into() };
        assert_eq!(ApiError::from_core(image).status(), StatusCode::BAD_REQUEST);
        assert_eq!(ApiError::TooLarge("big".into()).into_response().status(), StatusCode::PAYLOAD_TOO_LARGE);
    }
}
